#pragma once
// The synthetic Xsens generator (DESIGN.md §7): subjects of varied size, procedural motion
// covering the paper's Table 1 with transitions, planted feet that never slide, contact
// labels from the motion plan, IMU free accelerations at head and wrists with the impact
// transient of every foot strike (§3.9, §4.4) and sensor noise, and the six calibration
// poses (§3.3). Deterministic for a seed, independent of the thread count.
#include <cstdint>
#include <string>
#include <vector>

#include "data/clip.h"
#include "nn/rng.h"

namespace diva::data {

// The motion categories the generator covers, one per Table 1 family.
enum class Category : int {
  Idle, LookAround, StretchArms, TwistTorso, LeanUpperBody, Gestures,
  Walk, Jog, Run, WalkBackward, SideStep, PaceChange, CrouchWalk,
  Squat, Lunge, Kick, KneeLift, JumpingJack, TurnInPlace, WalkInPlace, Jump, Sit,
  Count
};
constexpr int kNumCategories = int(Category::Count);
const std::vector<std::string>& category_names();

// A synthetic subject: height and bone proportions give the skeleton offsets.
struct Subject {
  std::string id;
  double height = 1.74;  // metres
  double leg = 1, arm = 1, shoulder = 1, hip = 1, foot = 1;  // proportion factors (~1)
  model::Offsets offsets = model::Offsets::Zero();
  // Foot geometry in the foot frame (metres): ankle height above the sole, heel behind and
  // toe tip ahead of the ankle. Used for ground contact and the no-penetration guard.
  double ankle_height = 0, heel_back = 0, toe_front = 0;
};

constexpr double kMeanHeightCm = 173.77;  // the dataset's average subject (§3.9)
// Height in cm from N(173.77, 8.98^2) truncated to [159, 192] by rejection (§3.9), so the
// bounds hold without piling mass onto them as clamping would.
double sample_height_cm(nn::Rng& rng);
Subject make_subject(const std::string& id, double height_m, double leg, double arm, double shoulder,
                     double hip, double foot);
Subject sample_subject(const std::string& id, nn::Rng& rng);
// The default skeleton: the dataset's average subject (§3.9: 173.77 cm) with the
// generator's unit proportions. A Tracker starts from it until it is calibrated.
model::Offsets default_skeleton();

struct GenClipOptions {
  double fps = 60.0;
  double seconds = 60.0;     // clip length
  int oversample = 8;        // internal simulation rate = fps * oversample
  double acc_noise = 0.05;   // m/s^2, white sensor noise per axis at the output rate
  bool impacts = true;       // the foot-strike transients in the accelerometers (false: the
                             // motion's own acceleration only, for tests of derived channels)
  bool calibration = true;   // include the six calibration poses
};

// One clip: the given categories in order (each 4-10 s, repeated to fill the length),
// crossfaded into each other.
Clip generate_clip(const Subject& subject, const std::vector<Category>& plan, uint64_t seed,
                   const GenClipOptions& opt, const std::string& name);

// The six calibration poses of a subject (Fig. 4) with small per-call jitter: positions
// (6, J, 3) and orientations (6, J, 4), standing at `origin` facing `yaw`.
void calibration_poses(const Subject& subject, nn::Rng& rng, double yaw, const Vec3& origin,
                       std::vector<double>& positions, std::vector<double>& orientations);

struct GenOptions {
  uint64_t seed = 1;
  int subjects = 22;        // as the paper's dataset (§3.9)
  int test_subjects = 4;    // held out (§3.9)
  int val_subjects = 2;
  double hours = 1.0;       // total motion to generate
  double clip_seconds = 60.0;
  GenClipOptions clip;
};

struct ManifestEntry {
  std::string file;      // relative to the dataset directory
  std::string subject;
  std::string split;     // train | val | test
  double height_m = 0;
  int64_t frames = 0;
  double fps = 0;
  std::vector<std::string> categories;
  bool partial_body = false;  // build_manifest: the clip is partial-body (not written to manifest.tsv)
};

struct GenSummary {
  std::vector<ManifestEntry> clips;
  double seconds_of_motion = 0;
  double wall_seconds = 0;
};

// Generates a dataset into `dir` (created if needed): clip_XXXX.h5 files, generator.txt
// (the options it was made with, generator_stamp) and, last, manifest.tsv. Clips are
// generated in parallel (OpenMP) and written by the calling thread only.
GenSummary generate_dataset(const std::string& dir, const GenOptions& opt);

// The options a generated dataset depends on, one "key = value" line each (seed, subjects,
// test_subjects, val_subjects, hours, clip_seconds, fps, acc_noise, calibration,
// body_convention: a folder made before the MVN v4 convention differs in it).
std::string generator_stamp(const GenOptions& opt);
// Lines in which `dir`'s generator.txt differs from generator_stamp(opt), each as
// "key: the folder has X, asked for Y". Throws when the folder has no generator.txt.
std::vector<std::string> generator_mismatches(const std::string& dir, const GenOptions& opt);

// manifest.tsv: one line per clip, tab-separated, header first (docs/FORMAT.md).
void write_manifest(const std::string& path, const std::vector<ManifestEntry>& entries);
std::vector<ManifestEntry> read_manifest(const std::string& path);

// Indexes a folder of clips (e.g. converted Xsens recordings) as a dataset: reads and
// validates every *.h5 in `dir` (sorted by name), assigns each clip's split from its
// subject id (test_subjects -> test, val_subjects -> val, all others -> train), writes
// dir/manifest.tsv and returns its entries. Every clip needs a subject id; every listed
// subject must occur; a subject cannot be in both lists. Every clip may be held out (an
// evaluation-only dataset); training on it then stops at its empty train split.
std::vector<ManifestEntry> build_manifest(const std::string& dir, const std::vector<std::string>& test_subjects,
                                          const std::vector<std::string>& val_subjects);

}  // namespace diva::data
