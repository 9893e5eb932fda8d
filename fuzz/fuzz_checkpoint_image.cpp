// Checkpoints in memory (h5::File::open_image, the embedded-weights path): see
// fuzz_checkpoint.h. Also through the runtime's own entry, Tracker::from_memory.
#include "fuzz/fuzz_checkpoint.h"
#include "runtime/tracker.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const diva::fuzz::Hdf5HandlesClosed handles;
  diva::fuzz::load_every_way([&] { return diva::h5::File::open_image(data, size, "fuzzed image"); });
  try {
    diva::TrackerOptions o;
    o.threads = 1;
    diva::Tracker tr = diva::Tracker::from_memory(data, size, o, "fuzzed image");
    diva::TrackerFrame f;
    f.device[0].position[1] = 1.7;
    const diva::TrackerPose& p = tr.push(f);
    for (const diva::JointTransform& j : p.joint)
      for (double v : j.position) diva::fuzz::require(std::isfinite(v), "a loaded tracker's pose is finite");
  } catch (const diva::Error&) {
  }
  return 0;
}
