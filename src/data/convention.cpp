// Clips of an older body convention, re-expressed in the current one (issue 13).
#include "nn/error.h"
#include "data/clip.h"

namespace diva::data {

using namespace model;

std::string migrate_clip(Clip& c, int from) {
  DIVA_CHECK(from == 1 && kBodyConvention == 2, "migrate_clip: clip '", c.name, "': no migration from body convention ",
             from, " to ", kBodyConvention);
  if (check_convention(c.offsets).ok) return "already in MVN v4 segment frames: only its convention stamp changes";
  // Convention 1's arm frames are mvn_v3_frame's: R_old = R_v4 C_j. So R_v4 = R_old C_j^T,
  // and a child's offset in its parent's frame becomes C_parent o_old.
  Offsets o = c.offsets;
  const auto& par = segment_parents();
  for (int j = 1; j < kNumSegments; ++j) o.row(j) = (mvn_v3_frame(par[size_t(j)]) * c.offsets.row(j).transpose()).transpose();
  const ConventionCheck cc = check_convention(o);
  DIVA_CHECK(cc.ok, "migrate_clip: clip '", c.name, "' follows neither convention 1's arm frames nor MVN v4's (the offset ",
             "of ", segment_names()[size_t(cc.segment)], " is ", cc.angle_deg, " degrees off): re-convert it from its source");
  c.offsets = o;
  auto turn = [](std::vector<double>& q) {
    for (size_t i = 0; i + 3 < q.size(); i += 4) {
      const int j = int((i / 4) % kNumSegments);
      const Quat r = matrix_to_quat(Mat3(quat_to_matrix(Quat(q[i], q[i + 1], q[i + 2], q[i + 3])) *
                                         mvn_v3_frame(j).transpose()));
      for (int k = 0; k < 4; ++k) q[i + size_t(k)] = r[k];
    }
  };
  turn(c.orientations);
  turn(c.calib_orientations);
  return "arm segment frames turned from convention 1's (arms down at identity) into MVN v4's";
}

}  // namespace diva::data
