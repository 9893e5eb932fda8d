#include "support/mvnx_writer.h"

#include <cstdio>
#include <fstream>
#include <vector>

#include "model/rotation.h"
#include "model/skeleton.h"

namespace diva::test {

using namespace diva::data;
using namespace diva::model;

std::string write_mvnx(const Clip& c, const std::string& path, const MvnxWriteOptions& o) {
  std::ofstream f(path);
  char buf[64];
  auto num = [&](double v) {
    std::snprintf(buf, sizeof buf, "%.9g", v);
    return std::string(buf);
  };
  f << "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n";
  f << "<mvnx version=\"" << o.version << "\" xmlns=\"http://www.xsens.com/mvn/mvnx\">\n";
  f << "<mvn version=\"2022.0.0\" build=\"test\"/>\n<comment>round trip</comment>\n";
  f << "<subject label=\"" << c.subject_id << "\" frameRate=\"" << c.fps << "\" segmentCount=\"23\"";
  if (o.version >= 4) f << " configuration=\"" << o.configuration << "\"";
  f << ">\n<segments>\n";
  for (int j = 0; j < kNumSegments; ++j)
    if (j != o.drop_segment)
      f << "<segment label=\"" << segment_names()[j] << "\" id=\"" << j + 1 << "\"><points/></segment>\n";
  f << "</segments>\n";
  // Sensors in a different order than the trackers, plus one that is not a tracker.
  const std::vector<std::string> sensors = {"Pelvis", "RightHand", "Head", "LeftHand"};
  f << "<sensors>\n";
  for (const auto& s : sensors) f << "<sensor label=\"" << s << "\"/>\n";
  f << "</sensors>\n";
  if (o.contacts) {
    // Definition order differs from ours on purpose: the importer must follow it.
    f << "<footContactDefinition>\n";
    const int order[4] = {2, 3, 0, 1};
    for (int i = 0; i < 4; ++i)
      f << "<contactDefinition index=\"" << i << "\" label=\"" << heel_toe_names()[size_t(order[i])] << "\"/>\n";
    f << "</footContactDefinition>\n";
  }
  f << "<frames segmentCount=\"23\" sensorCount=\"" << sensors.size() << "\">\n";
  auto pose = [&](int64_t t) {
    f << "<orientation>";
    for (int j = 0; j < kNumSegments; ++j) {
      if (j == o.drop_segment) continue;
      const Quat q = yup_to_xsens(c.quat(t, j));
      for (int d = 0; d < 4; ++d) f << num(q[d]) << ' ';
    }
    f << "</orientation>\n<position>";
    for (int j = 0; j < kNumSegments; ++j) {
      if (j == o.drop_segment) continue;
      const Vec3 p = yup_to_xsens(c.pos(t, j));
      for (int d = 0; d < 3; ++d) f << num(p[d]) << ' ';
    }
    f << "</position>\n";
  };
  f << "<frame time=\"0\" index=\"\" tc=\"\" ms=\"\" type=\"identity\">\n";
  pose(0);
  f << "</frame>\n<frame time=\"0\" index=\"\" tc=\"\" ms=\"\" type=\"tpose\">\n";
  pose(0);
  f << "</frame>\n";
  for (int64_t t = 0; t < c.frames; ++t) {
    f << "<frame time=\"" << t * 1000 / 60 << "\" index=\"" << t << "\" tc=\"\" ms=\"\" type=\"normal\">\n";
    pose(t);
    if (o.acc) {
      f << "<sensorFreeAcceleration>";
      for (const auto& s : sensors) {
        const int si = c.sensor_index(s);
        const Vec3 a = si >= 0 ? yup_to_xsens(c.acc(t, si)) : Vec3(0.1, 0.2, 0.3);
        for (int d = 0; d < 3; ++d) f << num(a[d]) << ' ';
      }
      f << "</sensorFreeAcceleration>\n";
    }
    if (o.contacts) {
      f << "<footContacts>";
      const int order[4] = {2, 3, 0, 1};
      for (int i = 0; i < 4; ++i) f << int(c.heel_toe[size_t(t) * 4 + size_t(order[i])]) << ' ';
      f << "</footContacts>\n";
    }
    f << "</frame>\n";
  }
  f << "</frames>\n</subject>\n</mvnx>\n";
  return path;
}

}  // namespace diva::test
