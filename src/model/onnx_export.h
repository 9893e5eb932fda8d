#pragma once
// The F-Model's per-window inference as an ONNX graph (src/nn/onnx.h; docs/USER_GUIDE.md
// "Deploying through ONNX"): what diva::Tracker's network computes for one window, in
// eval mode, z = 0, BatchNorm folded into the convolutions before it, the input
// normalisation inside the graph, the B-Model's decoders (and its last encoder layer)
// only for the newest frame. Batch B is the graph symbol "batch"; T = 29.
//
// Inputs (float32):
//   x_proj, x_traj          (B, T, 81)  raw window features in R_proj / R_traj (data/features.h)
//   prev_lower_proj, _traj  (B, T, 72)  the previous window's lower_proj / lower_traj,
//                                       re-expressed in this window's frames; zeros at the first
//   traj_to_proj            (B, 3, 3)   R_traj -> R_proj (data::traj_to_proj)
// Outputs:
//   full                    (B, 207)    the newest frame's body in R_proj (23 x [p, c0, c1])
//   contact                 (B, 2)      its foot-contact probabilities (left, right)
//   lower_proj, lower_traj  (B, T, 72)  the two P-Models' lower bodies, for the next window
// Features, the re-expression of the feedback and the final pose (§3.7) stay outside
// (the runtime's; USER_GUIDE.md says why).
#include <string>

#include "model/networks.h"
#include "nn/onnx.h"

namespace diva::model {

struct OnnxExportOptions {
  bool use_contacts = true;  // the config's cvae.use_contacts: false feeds zero contacts to the L-Models
  nn::onnx::ModelInfo info;  // producer version, doc string, metadata_props
};

struct OnnxExport {
  std::string bytes;  // the serialised ModelProto
  int64_t nodes = 0, weights = 0;  // graph nodes, float values in initializers
};

// Throws for the AvatarPoser-style baseline (the runtime serves DivaTrack models only).
OnnxExport export_onnx(const FModel& m, const OnnxExportOptions& o = {});

}  // namespace diva::model
