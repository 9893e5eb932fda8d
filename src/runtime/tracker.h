#pragma once
// diva::Tracker: live DivaTrack inference (paper §3.7, §4.5; DESIGN.md §8). Three tracked
// devices (head, left hand, right hand: pose + free acceleration) in, one full-body pose
// (23 world-space segment transforms) and two foot-contact probabilities out, per frame.
//
// This header is the whole public surface; it needs nothing but the C++ standard library
// (the networks, Eigen and HDF5 stay behind the pimpl). src/runtime/diva_c.h wraps it for C.
//
// Conventions: world frame right-handed, Y up, metres, ground at y = 0; quaternions
// (w, x, y, z), body -> world; free accelerations in m/s^2 with gravity removed, in the
// world frame. Segment order and names are Xsens MVN's (joint_name()). Body convention:
// Xsens MVN v4's (docs/FORMAT.md): every segment orientation the identity is the T-pose,
// segment frames aligned with the world, so a device's rotation is its segment's MVN v4
// orientation and skeleton offsets are the T-pose's. A model trained in another
// convention is refused when loaded.
//
// What push() does with imperfect input:
// - Start-up: the first frame is taken to have been held still for the 29 frames before
//   it, so the very first push returns a pose; poses are flagged kWarmingUp until the
//   window holds 30 real frames. At that frame the lower-body feedback restarts from zero,
//   as the online protocol's first window does, so from then on push() returns what
//   train::evaluate_online (divaeval) returns for the same clip, bit for bit (both run
//   data::WindowInputs and model::FModel::forward_last_frame).
// - A tracker sample that is missing (valid = 0), non-finite, beyond physical bounds
//   (|p| > 1 km, |a| > 1000 m/s^2; every component is compared before any norm is formed,
//   so nothing overflows), or whose quaternion is more than 5 % from unit length (zero,
//   or scaled: kRotationNotUnit too; within 5 % it is normalised) is replaced by that
//   tracker's last good pose with zero acceleration (kHeld* flags). A hand never seen yet hangs at
//   the side of the head in the skeleton's neutral pose (the I-pose: arms down, palms in); without any
//   head sample yet there is nothing to place a body under: the neutral pose at the
//   origin (kNoTracking).
// - Time: the network runs on a fixed clock at the model's rate, the frame rate of its
//   training data, which the checkpoint records (TrackerOptions::fps = 0 takes it; any
//   other value must equal it). Input with jitter or dropped frames is put onto that
//   clock (linear positions and accelerations, slerp rotations between the two samples
//   around each tick); a tick within 1 % of a period of a sample takes the sample as it
//   is, so input at the model's rate goes through untouched. Input at another rate is
//   refused unless TrackerOptions::resample is set: once the median of the last 8
//   intervals between pushes is more than 5 % off the model's period, each push returns
//   the previous pose flagged kRateMismatch (and kRepeated) without running the network,
//   until the rate matches again; with resample set, any rate is resampled the same way.
//   A gap longer than max_gap, or a timestamp that goes backwards, restarts the history
//   from that frame (kRestarted); a non-finite timestamp makes the frame ignored
//   (kIgnored). A push that reaches no new tick returns the previous pose (kRepeated).
//   Timestamps must lie within +-kTrackerMaxTime (317 years: Unix time in seconds is
//   fine); beyond it doubles are too coarse for a clock (at 1e17 s they are 16 s apart),
//   so every such frame restarts the history (kRestarted: a start-up pose under the
//   trackers, never a frozen one).
// - Every returned number is finite: if the network's output is unusable the previous
//   pose is held and the feedback restarts (kModelFallback).
//
// Threads: a Tracker owns all its state and scratch, so several Trackers in one process
// (two avatars, two players) run side by side, each pushed from its own thread, and each
// gives exactly the poses it gives alone. One Tracker takes one push at a time, from any
// thread (it may be created on one and pushed from another). push() runs its work on
// TrackerOptions::threads threads by setting the calling thread's own OpenMP thread count
// for the length of the call (nn::ThreadScope) and putting it back on return: it changes
// no process-wide setting (OpenMP's for other threads, OpenBLAS's), and the caller's
// thread finds its setting as it was. The poses do not depend on the thread count.
#include <cstddef>
#include <cstdint>
#include <memory>
#include <string>

namespace diva {

constexpr int kTrackerJoints = 23;
constexpr int kTrackerDevices = 3;  // head, left hand, right hand
constexpr double kTrackerMaxTime = 1e10;  // s: |time| beyond this restarts every frame

struct DeviceSample {
  double position[3] = {0, 0, 0};          // m, world
  double rotation[4] = {1, 0, 0, 0};       // quaternion w, x, y, z, body -> world
  double acceleration[3] = {0, 0, 0};      // free acceleration, m/s^2, world
  int valid = 1;                           // 0: the sample is missing (dropped)
};

struct TrackerFrame {
  double time = 0;                          // seconds, any origin, increasing
  DeviceSample device[kTrackerDevices];     // head, left hand, right hand
};

struct JointTransform {
  double position[3];  // m, world
  double rotation[4];  // unit quaternion w, x, y, z (w >= 0), segment -> world
};

enum TrackerStatus : uint32_t {
  kWarmingUp = 1u << 0,      // the window still holds padded start-up frames
  kHeldHead = 1u << 1,       // that device's sample was unusable and was held
  kHeldLeftHand = 1u << 2,
  kHeldRightHand = 1u << 3,
  kRestarted = 1u << 4,      // a time jump restarted the history at this frame
  kRepeated = 1u << 5,       // no new model tick since the last push: the previous pose
  kNoTracking = 1u << 6,     // no head sample yet: neutral pose at the origin
  kModelFallback = 1u << 7,  // the network's output was unusable: previous pose held
  kIgnored = 1u << 8,        // non-finite timestamp: the frame was ignored
  kRotationNotUnit = 1u << 9,  // a device's quaternion was far from unit length (held, with its kHeld* bit)
  kRateMismatch = 1u << 10,    // input at another rate than the model's, resample off: refused
};

struct TrackerPose {
  double time = 0;                        // the model tick this pose is for (input clock)
  JointTransform joint[kTrackerJoints];   // segment order of joint_name()
  double contact[2] = {0, 0};             // left foot, right foot: probability of contact
  uint32_t status = 0;                    // TrackerStatus bits
  int ticks = 0;                          // model frames this push advanced (0, 1, ...)
};

// The six calibration poses of §3.3 (Fig. 4 order: T-pose, A-pose, I-pose, elbows bent
// up, elbows bent down, 90 degree bow), each the three devices' poses.
struct CalibrationPoses {
  DeviceSample pose[6][kTrackerDevices];
};

struct TrackerOptions {
  bool sample_z = false;      // z ~ N(0, I) from `seed` (one draw per stream per tick); else z = 0
  uint64_t seed = 1;
  // 1: serial. 2 (or more): the two P-Models run concurrently, one per thread, and the
  // B-Model's products use the threads. 0: the calling thread's OpenMP setting as it is.
  // For the length of each push only, on the pushing thread only (see Threads above).
  int threads = 1;
  // With threads >= 2: the P-Models concurrently (true), or one after the other with
  // threaded products (false; bench_latency compares the two).
  bool parallel_streams = true;
  // The model's rate: 0 takes the checkpoint's training rate (§3.9: 60 Hz); another value
  // must equal it (a model runs at the rate it was trained at). 0 or (0, 1000].
  double fps = 0;
  // Input at another rate than the model's: refused (false, kRateMismatch) or resampled
  // onto the model's clock (true).
  bool resample = false;
  double max_gap = 0.25;      // s: a longer gap, or time going backwards, restarts; (0, 10]
  // Ticks one push may run the network for. A push that spans more ticks (input slower
  // than the model, or a gap) runs it for the last ones only; the earlier ticks still
  // enter the window, and the lower-body feedback restarts from zero (as if dropped, in
  // distribution after §3.5's 90 % dropout). [1, 64].
  int max_forwards_per_push = 2;
  // Keep the network's inputs and outputs of the newest tick (last_window()).
  bool keep_window = false;
};

// The network's inputs and outputs at one model tick: exactly what the checkpoint's ONNX
// export (`divatrain export`, docs/USER_GUIDE.md) takes and gives for one window, so a
// deployment of that file can be checked against this runtime on the same windows.
struct NetworkWindow {
  static constexpr int kFrames = 29, kFeatures = 81, kLower = 72, kFull = 207;
  // Inputs: raw features in R_proj / R_traj, the fed-back lower bodies re-expressed in
  // this window's frames (zeros when there is no history), R_traj -> R_proj.
  float x_proj[kFrames][kFeatures], x_traj[kFrames][kFeatures];
  float prev_lower_proj[kFrames][kLower], prev_lower_traj[kFrames][kLower];
  float traj_to_proj[3][3];
  // Outputs: the newest frame's body (R_proj) and contacts, the P-Models' lower bodies.
  float full[kFull], contact[2];
  float lower_proj[kFrames][kLower], lower_traj[kFrames][kLower];
  bool sampled_z = false;  // z was drawn (sample_z): the export's z = 0 does not describe this tick
  double time = 0;         // the tick
};

struct TrackerInfo {
  std::string source;         // checkpoint path or image name
  std::string config_name;    // the training config's name (paper, quick, ...)
  int64_t step = 0;           // training steps behind the weights; 0: untrained
  int64_t parameters = 0;
  int64_t dim = 0, layers = 0, heads = 0;
  std::string kernels;        // the kernel table the products run on, and how it was chosen
  double fps = 0;             // the model's rate (its training data's)
  bool untrained() const { return step == 0; }
};

class Tracker {
 public:
  // From an F-Model checkpoint (divatrain's last.h5 / best.h5) or its bytes in memory
  // (diva::embedded_weights()). Throws std::runtime_error (diva::Error) with the reason.
  static Tracker from_file(const std::string& checkpoint, const TrackerOptions& opt = {});
  static Tracker from_memory(const void* data, size_t size, const TrackerOptions& opt = {},
                             const std::string& name = "embedded checkpoint");
  Tracker(Tracker&&) noexcept;
  Tracker& operator=(Tracker&&) noexcept;
  ~Tracker();

  // Skeleton: bone offsets (23 x 3, metres, parent frame, row 0 = pelvis = 0; the MVN v4
  // T-pose: arm offsets along -x on the right and +x on the left), from the
  // calibration model (§3.3; a `divatrain calib` checkpoint, file or image) and the six
  // poses, or given. Until either is called: a subject of the dataset's mean height
  // (173.77 cm, §3.9) with the synthetic generator's average proportions.
  void calibrate(const CalibrationPoses& poses, const std::string& calib_checkpoint);
  void calibrate(const CalibrationPoses& poses, const void* calib_image, size_t size,
                 const std::string& name = "calibration image");
  void set_skeleton(const double offsets[kTrackerJoints][3]);
  void skeleton(double offsets[kTrackerJoints][3]) const;

  // One input frame -> the pose of the newest model tick. Never throws, never returns a
  // non-finite number; see the header comment for what it does with imperfect input.
  const TrackerPose& push(const TrackerFrame& frame);
  // Forgets the history (the next push starts up again); keeps weights and skeleton.
  void reset();

  // With TrackerOptions::keep_window, the newest tick the network ran for; else null
  // (also before the first run).
  const NetworkWindow* last_window() const;

  TrackerInfo info() const;
  const TrackerOptions& options() const;
  static const char* joint_name(int j);  // Xsens segment name, e.g. "RightUpperLeg"

 private:
  struct Impl;
  explicit Tracker(std::unique_ptr<Impl> impl);
  std::unique_ptr<Impl> impl_;
};

// The checkpoint compiled into this binary by the CMake function diva_embed_weights()
// (cmake/DivaEmbed.cmake); defined only in targets that call it.
struct EmbeddedWeights {
  const void* data;
  size_t size;
  const char* name;  // the checkpoint's file name at build time
};
EmbeddedWeights embedded_weights();
// The calibration checkpoint compiled in by diva_embed_calibration(), for
// Tracker::calibrate(poses, data, size); defined only in targets that call it.
EmbeddedWeights embedded_calibration();

}  // namespace diva
