#include "model/inputs.h"

#include "nn/error.h"

namespace diva::model {

const char* accel_source_name(AccelSource a) {
  switch (a) {
    case AccelSource::Imu: return "imu";
    case AccelSource::FiniteDiff: return "finite_diff";
    case AccelSource::None: return "none";
  }
  return "?";
}

AccelSource parse_accel_source(const std::string& s) {
  for (AccelSource a : {AccelSource::Imu, AccelSource::FiniteDiff, AccelSource::None})
    if (s == accel_source_name(a)) return a;
  DIVA_FAIL("acceleration source '", s, "' is not one of imu, finite_diff, none");
}

}  // namespace diva::model
