// The C API (runtime/diva_c.h) with random frames: every push returns DIVA_OK and a pose
// that is finite, with unit quaternions and contact probabilities in [0, 1], whatever
// the frames hold; random options, skeletons and calibration poses are accepted or
// refused with an error code, never a crash.
//
// Input: one flags byte, then frames of 1 + 8 x 31 bytes or 1 + 31 bytes each (by the
// frame's first byte): raw doubles (any bit pattern: NaN, Inf, 1e300, denormals), or a
// walk through a plausible session perturbed by the bytes (small jitter, dropped devices,
// time steps of any size, held and backwards clocks).
#include <cmath>
#include <cstring>
#include <string>
#include <vector>

#include "fuzz/fuzz_common.h"
#include "model/model_file.h"
#include "model/networks.h"
#include "nn/checkpoint.h"
#include "runtime/diva_c.h"
#include "train/config.h"

namespace {

// A tiny untrained F-Model and calibration model, made once in memory by the project's
// own writers (the weights do not matter here, only that the network runs).
struct Models {
  std::vector<char> fmodel, calib;
};

std::vector<char> slurp(const std::string& path) {
  FILE* f = std::fopen(path.c_str(), "rb");
  diva::fuzz::require(f != nullptr, "scratch checkpoint readable");
  std::vector<char> b;
  char buf[65536];
  size_t n;
  while ((n = std::fread(buf, 1, sizeof buf, f)) > 0) b.insert(b.end(), buf, buf + n);
  std::fclose(f);
  std::remove(path.c_str());
  return b;
}

const Models& models() {
  static const Models m = [] {
    using namespace diva;
    train::TrainConfig cfg;
    cfg.model.name = "fuzz";
    cfg.model.net.dim = 8, cfg.model.net.heads = 2, cfg.model.net.layers = 1, cfg.model.net.ff = 8, cfg.model.net.latent = 4;
    cfg.model.net.dec_hidden = 4, cfg.model.net.dec_kernel = 5;
    cfg.model.calib_hidden = 8;
    Models out;
    const std::string base = fuzz::scratch_dir() + "/diva_fuzz_c_api_" + std::to_string(getpid());
    nn::Rng rng(1);
    model::FModel f(cfg.model.net, rng);
    nn::CheckpointInfo info;
    info.config = cfg.to_toml();
    nn::save_checkpoint(base + "_f.h5", f, nullptr, info, [](h5::File& h) { model::write_training_meta(h, 60); });
    model::CalibModel c(cfg.model.calib_hidden, rng);
    nn::save_checkpoint(base + "_c.h5", c, nullptr, info, [](h5::File& h) { model::write_calib_meta(h); });
    out.fmodel = slurp(base + "_f.h5");
    out.calib = slurp(base + "_c.h5");
    return out;
  }();
  return m;
}

struct Reader {
  const uint8_t* p;
  size_t n;
  bool take(void* out, size_t k) {
    if (n < k) return false;
    std::memcpy(out, p, k);
    p += k, n -= k;
    return true;
  }
  double jitter(double scale) {  // a small signed perturbation from one byte
    int8_t b = 0;
    take(&b, 1);
    return scale * double(b) / 128.0;
  }
};

void check_pose(const diva_pose& p) {
  using diva::fuzz::require;
  for (const diva_joint& j : p.joint) {
    double q = 0;
    for (double v : j.position) require(std::isfinite(v), "joint positions are finite");
    for (double v : j.rotation) require(std::isfinite(v), "joint rotations are finite"), q += v * v;
    require(std::abs(q - 1) < 1e-6, "joint rotations are unit quaternions");
  }
  for (double c : p.contact) require(c >= 0 && c <= 1, "contacts are probabilities");
  require(std::isfinite(p.time), "the pose time is finite");
  require(p.ticks >= 0, "ticks are counted");
}

void fill_device(diva_device_sample& d, double t, int k) {
  const double side = k == 0 ? 0 : (k == 1 ? 0.3 : -0.3);
  d.position[0] = side + 0.2 * std::sin(t);
  d.position[1] = k == 0 ? 1.7 : 1.0 + 0.1 * std::sin(2 * t);
  d.position[2] = 0.5 * t;
  const double yaw = 0.3 * std::sin(0.5 * t);
  d.rotation[0] = std::cos(yaw / 2), d.rotation[1] = 0, d.rotation[2] = std::sin(yaw / 2), d.rotation[3] = 0;
  d.acceleration[0] = d.acceleration[1] = d.acceleration[2] = 0;
  d.valid = 1;
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const Models& m = models();
  const diva::fuzz::Hdf5HandlesClosed handles;
  Reader in{data, size};
  uint8_t flags = 0;
  in.take(&flags, 1);
  diva_options o;
  diva_default_options(&o);
  o.threads = 1;
  if (flags & 1) {  // options from the input: accepted or refused
    in.take(&o.fps, 8);
    in.take(&o.max_gap, 8);
    in.take(&o.max_forwards_per_push, sizeof(int));
    in.take(&o.sample_z, sizeof(int));
  }
  // Inputs that change nothing but frames share one tracker (reset: each input starts
  // afresh); options, skeletons and calibration get a tracker of their own.
  static diva_tracker* shared = [&] {
    diva_options d;
    diva_default_options(&d);
    d.threads = 1;
    diva_tracker* s = nullptr;
    diva::fuzz::require(diva_create_from_memory(m.fmodel.data(), m.fmodel.size(), &d, &s) == DIVA_OK, "tracker");
    return s;
  }();
  diva_tracker* t = shared;
  if (flags & 7) {
    t = nullptr;
    if (diva_create_from_memory(m.fmodel.data(), m.fmodel.size(), &o, &t) != DIVA_OK) {
      diva::fuzz::require(t == nullptr && *diva_last_error() != '\0', "a refused tracker says why");
      return 0;
    }
  } else {
    diva_reset(t);
  }
  if (flags & 2) {  // a skeleton from the input
    double off[DIVA_NUM_JOINTS * 3];
    if (in.take(off, sizeof off)) diva_set_skeleton(t, off);
  }
  if (flags & 4) {  // calibration poses from the input
    diva_calibration_poses poses;
    if (in.take(&poses, sizeof poses)) diva_calibrate_from_memory(t, &poses, m.calib.data(), m.calib.size());
  }
  double clock = 0;
  for (int frame = 0; frame < 64 && in.n > 0; ++frame) {
    uint8_t mode = 0;
    in.take(&mode, 1);
    diva_frame f;
    if (mode & 1) {  // raw bits
      double v[31];
      if (!in.take(v, sizeof v)) break;
      f.time = v[0];
      for (int k = 0; k < 3; ++k) {
        std::memcpy(f.device[k].position, v + 1 + 10 * k, 3 * 8);
        std::memcpy(f.device[k].rotation, v + 4 + 10 * k, 4 * 8);
        std::memcpy(f.device[k].acceleration, v + 8 + 10 * k, 3 * 8);
        f.device[k].valid = (mode >> (1 + k)) & 1;
      }
    } else {  // a plausible session, perturbed
      const int step = mode >> 5;  // 0: same time, 1..7: 1/60 s steps, big ones, backwards
      clock += step == 0 ? 0 : step == 6 ? 1.0 : step == 7 ? -0.05 : step / 60.0;
      f.time = clock;
      for (int k = 0; k < 3; ++k) {
        fill_device(f.device[k], clock, k);
        for (double& c : f.device[k].position) c += in.jitter(0.05);
        for (double& c : f.device[k].rotation) c += in.jitter(0.2);
        for (double& c : f.device[k].acceleration) c += in.jitter(50);
        f.device[k].valid = ((mode >> (1 + k)) & 1) ? 0 : 1;
      }
    }
    diva_pose p;
    diva::fuzz::require(diva_push(t, &f, &p) == DIVA_OK, "push succeeds");
    check_pose(p);
    if ((mode & 0x1f) == 0x1e) diva_reset(t);
  }
  if (t != shared) diva_destroy(t);
  return 0;
}
