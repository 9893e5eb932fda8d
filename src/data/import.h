#pragma once
// Importers for `divadata convert` (DESIGN.md §7): Xsens MVNX (XML, versions 3 and 4,
// streamed with expat so memory follows the output clip, never the XML) and Xsens MVN
// BVH. Both produce a validated Clip in our Y-up frame; missing channels are derived and
// flagged, and every such decision is listed in the report for the console.
#include <string>
#include <vector>

#include "data/clip.h"

namespace diva::data {

struct ImportOptions {
  bool allow_partial = false;  // accept UpperBody / LowerBody MVN configurations
  double target_fps = 0;       // 0 keeps the file's rate; else an integer divisor of it
  std::string subject_id;      // overrides the file's subject label when set
  double subject_height = 0;   // metres, when known (MVNX and BVH do not carry it reliably)
  std::string category = "unknown";  // motion category of the whole clip
};

struct ImportReport {
  std::vector<std::string> notes;  // one line each: derived channels, dropped frames, ...
};

Clip import_mvnx(const std::string& path, const ImportOptions& opt = {}, ImportReport* report = nullptr);
Clip import_bvh(const std::string& path, const ImportOptions& opt = {}, ImportReport* report = nullptr);
// By extension: .mvnx or .bvh (case-insensitive).
Clip import_file(const std::string& path, const ImportOptions& opt = {}, ImportReport* report = nullptr);

// The Xsens BVH joint name of each segment (Hips, Chest, ... LeftToe), in segment order.
const std::vector<std::string>& bvh_joint_names();

}  // namespace diva::data
