#pragma once
// Writers of the real formats the importers read (`divadata export`, issue 13): every clip,
// generated or converted, can be written as an Xsens MVNX or MVN-style BVH file and read
// back, so the importers are tested through files shaped like real exports.
#include <string>

#include "data/clip.h"

namespace diva::data {

struct MvnxExportOptions {
  // 4: MVN v4 segment frames, the clip's own orientations (identity = T-pose).
  // 3: the same motion in v3-style segment frames (model::mvn_v3_frame): every
  //    orientation and the calibration frames turned by C_j, as a v3 file's would be.
  int version = 4;
  // false: leave out <sensorFreeAcceleration> even when the clip's accelerations were
  // measured (an export of positions and orientations only, which the importer derives).
  bool accelerations = true;
};

// MVNX (XML, Xsens Z-up frame, x forward, y left): <mvnx version>, <subject frameRate
// configuration="FullBody">, the 23 <segment>s (each with its children's joint points in
// the segment frame, pos_b), the clip's <sensors>, <footContactDefinition>, then the MVN
// calibration frames `identity` (every orientation the identity, so the body shows the
// version's rest pose) and `tpose` (the subject in a T-pose facing +x, feet on the
// ground), then one `normal` frame per clip frame with <orientation>, <position>,
// <sensorFreeAcceleration> (only when the clip's accelerations were measured, not
// derived) and <footContacts> (only when the clip's contacts were not derived). Numbers
// with 9 significant digits. Written to a temp file and renamed.
void write_mvnx(const std::string& path, const Clip& clip, const MvnxExportOptions& opt = {});

// BVH in the Xsens MVN naming (Hips, Chest, ... LeftToe; data::bvh_joint_names()),
// centimetres, Y up, our world axes: OFFSETs are the clip's skeleton offsets (the rest
// pose, identity rotations); the root has Xposition Yposition Zposition Zrotation Xrotation
// Yrotation, every other joint Zrotation Xrotation Yrotation: the parent-relative rotation
// L = Rz(a) Rx(b) Ry(c), in degrees. Each frame's angles are the Euler solution nearest
// the previous frame's, so the curves stay continuous under Blender's and MotionBuilder's
// interpolation. data::import_bvh reads it back. Positions other than the pelvis's are
// not written: a BVH is its offsets and rotations.
void write_bvh(const std::string& path, const Clip& clip);

// By extension: .mvnx or .bvh (case-insensitive).
void export_file(const std::string& path, const Clip& clip, const MvnxExportOptions& opt = {});

}  // namespace diva::data
