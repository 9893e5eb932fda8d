#pragma once
// The checkpoint readers on one open file (fuzz_checkpoint.cpp reads it from disk,
// fuzz_checkpoint_image.cpp from memory): the F-Model loader (divatrack, divaeval), the
// calibration loader, and load_checkpoint with an optimizer (divatrain --resume) into a
// small fixed module. Each gives its model or a diva::Error.
#include <cmath>
#include <functional>

#include "fuzz/fuzz_common.h"
#include "model/model_file.h"
#include "nn/checkpoint.h"
#include "nn/error.h"
#include "nn/layers.h"

namespace diva::fuzz {

inline void load_every_way(const std::function<h5::File()>& open) {
  try {
    model::LoadedFModel lm = model::load_fmodel(open());
    require(lm.model != nullptr, "load_fmodel returns a model");
  } catch (const Error&) {
  }
  try {
    model::LoadedCalib lc = model::load_calib(open());
    require(lc.model != nullptr, "load_calib returns a model");
  } catch (const Error&) {
  }
  try {
    // The seed corpus' linear_adam checkpoints hold this module and its Adam state.
    nn::Rng rng(2);
    nn::LinearOptions lo;
    lo.in = 3;
    lo.out = 2;
    nn::Linear lin(lo, rng);
    nn::Adam adam(lin.named_parameters(), {});
    nn::load_checkpoint(open(), lin, &adam);
  } catch (const Error&) {
  }
}

}  // namespace diva::fuzz
