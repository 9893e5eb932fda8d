#pragma once
// Channels an import may lack, derived from the motion, and flagged as derived on the clip
// (DESIGN.md §7). Derived accelerations lack the impact transients real IMUs measure
// (§3.9, §4.4), which is why the flag travels with the clip.
#include <string>
#include <vector>

#include "data/clip.h"

namespace diva::data {

// Accelerations from positions (issue 13). A plain second difference multiplies position
// jitter by fps^2 sqrt(6) per axis (1.5 mm of motion-capture jitter at 60 Hz: 13 m/s^2,
// ten times a headset IMU's whole signal), so the derivation low-passes: a Savitzky-Golay
// second derivative, the second derivative of a quadratic least-squares fit over 2M + 1
// frames centred on each frame (M = 1 is the plain central second difference; the window
// slides inwards at the ends). M is chosen per trajectory: the smallest M whose output
// noise, for the trajectory's own position jitter (position_jitter), stays within
// kDerivedAccNoise per axis, and at most kDerivedAccMaxWindow seconds. Clean trajectories
// (generated clips) thus keep every frequency the frame rate can carry; noisy recordings
// get the window their noise needs, and the import note states the window and its -3 dB
// frequency (sg_cutoff_hz; at 60 Hz M = 1 -> 19.1 Hz, 3 -> 6.2 Hz, 7 -> 2.8 Hz (what 1.5 mm
// of jitter needs), 15 -> 1.3 Hz, the widest).
constexpr double kDerivedAccNoise = 0.2;       // m/s^2 per axis, about a headset IMU's noise floor
constexpr double kDerivedAccMaxWindow = 0.5;   // s

// The filter with half-width M (M >= 1), on a (T, 3) trajectory sampled at fps: units of x
// per s^2. T >= 3 (M shrinks to fit a short input).
std::vector<Vec3> sg_second_derivative(const std::vector<Vec3>& x, double fps, int half_width);
// Its gain at f Hz (1: the exact second derivative) and its -3 dB frequency.
double sg_gain(int half_width, double fps, double f_hz);
double sg_cutoff_hz(int half_width, double fps);
// Output noise per axis for white position noise of 1 m per axis: 2 fps^2 |w|.
double sg_noise_gain(int half_width, double fps);
// White position jitter of a trajectory, m per axis: the robust (median) scale of its
// fourth differences divided by sqrt(70), their gain for white noise; smooth motion at the
// frame rates of motion capture adds little to them.
double position_jitter(const std::vector<Vec3>& x);
// The half-width the rule above picks for a jitter at fps.
int sg_half_width_for(double jitter_m, double fps);

// What was derived for one sensor.
struct DerivedAcc {
  std::string sensor;
  double jitter = 0;    // m per axis, estimated
  int half_width = 1;   // M
  double cutoff_hz = 0; // -3 dB
};

// Free acceleration of every sensor from its segment's positions with the filter above,
// m/s^2, world frame. Adds Head, LeftHand, RightHand when absent; flags acc_derived.
std::vector<DerivedAcc> derive_free_acc(Clip& clip);
// One line for the import note: the windows and cutoffs used.
std::string describe(const std::vector<DerivedAcc>& d, double fps);
// Foot contacts (and heel/toe) from height above the clip's ground and speed: a foot
// point is in contact when it is within 4 cm of the ground level (the 2nd percentile of
// its height) and moves slower than 0.3 m/s.
void derive_contacts(Clip& clip);

}  // namespace diva::data
