#include "model/reconstruct.h"

namespace diva::model {

namespace {
Mat3 rot_at(const float* y, int j) {
  Vec6 d;
  for (int k = 0; k < 6; ++k) d[k] = double(y[j * 9 + 3 + k]);
  return sixd_to_matrix(d);
}
}  // namespace

Pose reconstruct_pose(const float* y, const Vec3& head_pos, const Offsets& offsets) {
  Pose p;
  for (int j = 0; j < kNumSegments; ++j) p.rot[size_t(j)] = rot_at(y, j);
  // p_child = p_parent + G_parent offset_child, so walking up from the head:
  // p_parent = p_child - G_parent offset_child, along Head -> Neck -> T8 -> ... -> Pelvis.
  const auto& parents = segment_parents();
  Vec3 pos = head_pos;
  for (int j = Head; j != Pelvis; j = parents[size_t(j)]) {
    const int parent = parents[size_t(j)];
    pos -= p.rot[size_t(parent)] * offsets.row(j).transpose();
  }
  p.pos = positions_from_global(pos, p.rot, offsets);
  return p;
}

Pose pose_from_vector(const float* y) {
  Pose p;
  for (int j = 0; j < kNumSegments; ++j) {
    p.rot[size_t(j)] = rot_at(y, j);
    p.pos[size_t(j)] = Vec3(y[j * 9], y[j * 9 + 1], y[j * 9 + 2]);
  }
  return p;
}

}  // namespace diva::model
