#pragma once
// Importers for `divadata convert` (DESIGN.md §7): Xsens MVNX (XML, versions 3 and 4,
// streamed with expat so memory follows the output clip, never the XML) and Xsens MVN
// BVH. Both produce a validated Clip in our Y-up frame; missing channels are derived and
// flagged, and every such decision is listed in the report for the console.
//
// Every import then takes the same steps (issue 13): one rigid skeleton is fitted to the
// recording and the positions re-solved on it (fit_rigid_skeleton; the report keeps the
// worst forward-kinematics residual and the largest bone-length spread), the clip is
// resampled to ImportOptions::target_fps when one is given (resample_clip), and missing
// accelerations and contacts are derived at the output rate (data/derive.h).
//
// MVNX v3 files express some segment frames differently from v4 (the arms): the importer
// reads each segment's frame from the file's own `tpose` calibration frame (the body in a
// T-pose, where MVN v4 orientations are the identity up to the subject's heading) and
// re-expresses every orientation in v4's frames; a v3 file without a tpose frame is
// refused.
#include <string>
#include <vector>

#include "data/clip.h"
#include "data/resample.h"

namespace diva::data {

struct ImportOptions {
  bool allow_partial = false;  // accept UpperBody / LowerBody MVN configurations (recorded on the clip)
  double target_fps = 0;       // 0 keeps the file's rate; else resampled to it (data::resample_clip)
  std::string subject_id;      // overrides the file's subject label when set
  double subject_height = 0;   // metres, when known (MVNX and BVH do not carry it reliably)
  std::string category = "unknown";  // motion category of the whole clip
};

struct ImportReport {
  std::vector<std::string> notes;  // one line each: derived channels, resampling, the fit, ...
  // The rigid skeleton fitted to the recording (before any resampling): max_residual is
  // the worst |recorded position - forward kinematics from the orientations and the
  // fitted bone offsets|, the check that the orientations are what the positions say.
  RigidFit rigid;
  int mvnx_version = 0;  // 3 or 4 for MVNX input
};

Clip import_mvnx(const std::string& path, const ImportOptions& opt = {}, ImportReport* report = nullptr);
Clip import_bvh(const std::string& path, const ImportOptions& opt = {}, ImportReport* report = nullptr);
// By extension: .mvnx or .bvh (case-insensitive).
Clip import_file(const std::string& path, const ImportOptions& opt = {}, ImportReport* report = nullptr);

// Imports `input` and writes the clip to `output` (write_clip). Refuses an output that is
// the input itself (the same file under any path), which would replace the recording.
Clip convert_file(const std::string& input, const std::string& output, const ImportOptions& opt = {},
                  ImportReport* report = nullptr);

// The steps every importer ends with (see the top): `clip` at the source's rate with
// positions, orientations and, when measured, free accelerations and heel/toe contacts.
// `where` names the file in messages.
void finish_import(Clip& clip, bool acc_measured, bool contacts_measured, const ImportOptions& opt,
                   ImportReport& report, const std::string& where);

// The Xsens BVH joint name of each segment (Hips, Chest, ... LeftToe), in segment order.
const std::vector<std::string>& bvh_joint_names();

}  // namespace diva::data
