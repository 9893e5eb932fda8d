#include "data/derive.h"

#include <algorithm>
#include <cmath>

#include "nn/error.h"

namespace diva::data {

void derive_free_acc(Clip& c) {
  DIVA_CHECK(c.frames >= 3, "derive_free_acc: clip '", c.name, "' has ", c.frames, " frames, need >= 3");
  for (const auto& s : required_sensors())
    if (c.sensor_index(s) < 0) c.sensors.push_back(s);
  const int64_t T = c.frames, S = int64_t(c.sensors.size());
  c.free_acc.assign(size_t(T * S * 3), 0.0);
  const double f2 = c.fps * c.fps;
  for (int s = 0; s < S; ++s) {
    const int seg = model::segment_index(c.sensors[size_t(s)]);
    DIVA_CHECK(seg >= 0, "derive_free_acc: sensor '", c.sensors[size_t(s)], "' is not a segment");
    for (int64_t t = 0; t < T; ++t) {
      const int64_t m = std::clamp<int64_t>(t, 1, T - 2);  // ends reuse the nearest interior value
      c.set_acc(t, s, (c.pos(m + 1, seg) - 2 * c.pos(m, seg) + c.pos(m - 1, seg)) * f2);
    }
  }
  c.acc_derived = true;
}

void derive_contacts(Clip& c) {
  const int64_t T = c.frames;
  DIVA_CHECK(T >= 2, "derive_contacts: clip '", c.name, "' has ", T, " frames, need >= 2");
  // Heel ~ the Foot segment origin (ankle), toe ~ the Toe segment origin.
  const int pts[4] = {model::LeftFoot, model::LeftToe, model::RightFoot, model::RightToe};
  c.heel_toe.assign(size_t(T) * 4, 0);
  c.contacts.assign(size_t(T) * 2, 0);
  for (int k = 0; k < 4; ++k) {
    std::vector<double> y(static_cast<size_t>(T));
    for (int64_t t = 0; t < T; ++t) y[size_t(t)] = c.pos(t, pts[k]).y();
    std::vector<double> sorted = y;
    const size_t q = size_t(0.02 * double(T - 1));
    std::nth_element(sorted.begin(), sorted.begin() + q, sorted.end());
    const double ground = sorted[q];
    for (int64_t t = 0; t < T; ++t) {
      const int64_t a = std::max<int64_t>(0, t - 1), b = std::min<int64_t>(T - 1, t + 1);
      const double speed = (c.pos(b, pts[k]) - c.pos(a, pts[k])).norm() * c.fps / double(b - a);
      c.heel_toe[size_t(t) * 4 + k] = (y[size_t(t)] - ground < 0.04 && speed < 0.3) ? 1 : 0;
    }
  }
  for (int64_t t = 0; t < T; ++t)
    for (int f = 0; f < 2; ++f)
      c.contacts[size_t(t) * 2 + f] = c.heel_toe[size_t(t) * 4 + 2 * f] | c.heel_toe[size_t(t) * 4 + 2 * f + 1];
  c.contacts_derived = true;
}

}  // namespace diva::data
