#include "data/export.h"

#include <unistd.h>

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <functional>

#include "data/import.h"
#include "nn/error.h"

namespace diva::data {

using model::kNumSegments;
namespace {
constexpr int J = kNumSegments;
constexpr double kPi = 3.14159265358979323846;
constexpr double kDeg = 180.0 / kPi;

std::string num(double v) {
  char b[32];
  std::snprintf(b, sizeof b, "%.9g", v);
  return b;
}

// Writes through `body` into a temp file next to `path`, renamed into place when complete.
void write_text_atomically(const std::string& path, const char* who, const std::function<void(std::ostream&)>& body) {
  const std::string tmp = path + ".tmp." + std::to_string(::getpid());
  {
    std::ofstream f(tmp);
    DIVA_CHECK(f.good(), who, ": cannot write ", path);
    body(f);
    f.flush();
    if (!f.good()) {
      f.close();
      std::filesystem::remove(tmp);
      DIVA_FAIL(who, ": error writing ", path, " (disk full?)");
    }
  }
  std::filesystem::rename(tmp, path);
}

// L = Rz(a) Rx(b) Ry(c), radians, the solution nearest `prev` (each angle unwrapped too).
Vec3 euler_zxy(const Mat3& L, const Vec3& prev) {
  const double b = std::asin(std::clamp(L(2, 1), -1.0, 1.0));
  const double a = std::atan2(-L(0, 1), L(1, 1));
  const double c = std::atan2(-L(2, 0), L(2, 2));
  auto near = [](double x, double ref) { return x + 2 * kPi * std::round((ref - x) / (2 * kPi)); };
  const Vec3 s1(near(a, prev[0]), near(b, prev[1]), near(c, prev[2]));
  const Vec3 s2(near(a + kPi, prev[0]), near(kPi - b, prev[1]), near(c + kPi, prev[2]));
  return (s1 - prev).squaredNorm() <= (s2 - prev).squaredNorm() ? s1 : s2;
}

}  // namespace

void write_mvnx(const std::string& path, const Clip& c, const MvnxExportOptions& opt) {
  DIVA_CHECK(opt.version == 3 || opt.version == 4, "write_mvnx: ", path, ": version ", opt.version,
             ", expected 3 or 4");
  validate_clip(c, "write_mvnx " + path);
  const auto& names = model::segment_names();
  const auto& par = model::segment_parents();
  // Body frames of the written version: R_file = R_v4 * C_j.
  std::array<Mat3, J> C;
  for (int j = 0; j < J; ++j) C[size_t(j)] = opt.version == 3 ? model::mvn_v3_frame(j) : Mat3(Mat3::Identity());
  std::array<Quat, J> Cq;
  for (int j = 0; j < J; ++j) Cq[size_t(j)] = model::matrix_to_quat(C[size_t(j)]);
  const bool acc = opt.accelerations && !c.acc_derived, contacts = !c.contacts_derived;
  write_text_atomically(path, "write_mvnx", [&](std::ostream& f) {
    f << "<?xml version=\"1.0\" encoding=\"UTF-8\"?>\n";
    f << "<mvnx version=\"" << opt.version << "\" xmlns=\"http://www.xsens.com/mvn/mvnx\">\n";
    f << "<mvn version=\"divatrack\" build=\"divadata export\"/>\n";
    f << "<comment>" << c.name << " (" << c.source << ") written by divadata export</comment>\n";
    f << "<subject label=\"" << c.subject_id << "\" frameRate=\"" << num(c.fps)
      << "\" segmentCount=\"23\" recDate=\"\" originalFilename=\"" << c.name
      << "\" configuration=\"FullBody\" userScenario=\"\" processingQuality=\"\">\n";
    f << "<comment></comment>\n<segments>\n";
    for (int j = 0; j < J; ++j) {
      f << "<segment label=\"" << names[size_t(j)] << "\" id=\"" << j + 1 << "\">\n<points>\n";
      f << "<point label=\"p" << names[size_t(j)] << "\"><pos_b>0 0 0</pos_b></point>\n";
      for (int k = 1; k < J; ++k) {
        if (par[size_t(k)] != j) continue;
        const Vec3 o = model::yup_to_xsens(Vec3(C[size_t(j)].transpose() * c.offsets.row(k).transpose()));
        f << "<point label=\"j" << names[size_t(k)] << "\"><pos_b>" << num(o.x()) << ' ' << num(o.y()) << ' '
          << num(o.z()) << "</pos_b></point>\n";
      }
      f << "</points>\n</segment>\n";
    }
    f << "</segments>\n<sensors>\n";
    for (const std::string& s : c.sensors) f << "<sensor label=\"" << s << "\"/>\n";
    f << "</sensors>\n";
    if (contacts) {
      f << "<footContactDefinition>\n";
      for (int i = 0; i < 4; ++i)
        f << "<contactDefinition index=\"" << i << "\" label=\"" << heel_toe_names()[size_t(i)] << "\"/>\n";
      f << "</footContactDefinition>\n";
    }
    f << "<frames segmentCount=\"23\" sensorCount=\"" << c.sensors.size() << "\" jointCount=\"22\">\n";
    // A pose: file-frame orientations from our v4 ones, positions in Xsens axes.
    auto pose = [&](const model::Rotations& G, const model::Positions& P) {
      f << "<orientation>";
      for (int j = 0; j < J; ++j) {
        const Quat q = model::yup_to_xsens(Quat(model::matrix_to_quat(G[size_t(j)] * C[size_t(j)])));
        for (int d = 0; d < 4; ++d) f << (j || d ? " " : "") << num(q[d]);
      }
      f << "</orientation>\n<position>";
      for (int j = 0; j < J; ++j) {
        const Vec3 p = model::yup_to_xsens(P[size_t(j)]);
        for (int d = 0; d < 3; ++d) f << (j || d ? " " : "") << num(p[d]);
      }
      f << "</position>\n";
    };
    // The calibration frames: identity orientations in the file's frames (R_v4 = C^T), and
    // the T-pose (R_v4 = I), each standing on the ground at the origin.
    auto standing = [&](const model::Rotations& G) {
      model::Positions P = model::positions_from_global(Vec3::Zero(), G, c.offsets);
      double low = 0;
      for (const Vec3& p : P) low = std::min(low, p.y());
      for (Vec3& p : P) p.y() -= low;
      return P;
    };
    model::Rotations Gid, Gt;
    for (int j = 0; j < J; ++j) Gid[size_t(j)] = C[size_t(j)].transpose(), Gt[size_t(j)] = Mat3::Identity();
    f << "<frame time=\"0\" index=\"\" tc=\"\" ms=\"\" type=\"identity\">\n";
    pose(Gid, standing(Gid));
    f << "</frame>\n<frame time=\"0\" index=\"\" tc=\"\" ms=\"\" type=\"tpose\">\n";
    pose(Gt, standing(Gt));
    f << "</frame>\n";
    model::Rotations G;
    model::Positions P;
    for (int64_t t = 0; t < c.frames; ++t) {
      f << "<frame time=\"" << std::llround(1000.0 * double(t) / c.fps) << "\" index=\"" << t
        << "\" tc=\"\" ms=\"\" type=\"normal\">\n";
      for (int j = 0; j < J; ++j) G[size_t(j)] = c.rot(t, j), P[size_t(j)] = c.pos(t, j);
      pose(G, P);
      if (acc) {
        f << "<sensorFreeAcceleration>";
        for (size_t s = 0; s < c.sensors.size(); ++s) {
          const Vec3 a = model::yup_to_xsens(c.acc(t, int(s)));
          for (int d = 0; d < 3; ++d) f << (s || d ? " " : "") << num(a[d]);
        }
        f << "</sensorFreeAcceleration>\n";
      }
      if (contacts) {
        f << "<footContacts>";
        for (int i = 0; i < 4; ++i) {
          const int v = c.heel_toe.empty() ? c.contacts[size_t(t) * 2 + size_t(i / 2)] : c.heel_toe[size_t(t) * 4 + size_t(i)];
          f << (i ? " " : "") << v;
        }
        f << "</footContacts>\n";
      }
      f << "</frame>\n";
    }
    f << "</frames>\n</subject>\n</mvnx>\n";
  });
}

void write_bvh(const std::string& path, const Clip& c) {
  DIVA_CHECK(c.frames >= 1, "write_bvh: ", path, ": no frames");
  DIVA_CHECK(c.fps > 0, "write_bvh: ", path, ": frame rate ", c.fps);
  DIVA_CHECK(c.positions.size() == size_t(c.frames) * J * 3 && c.orientations.size() == size_t(c.frames) * J * 4,
             "write_bvh: ", path, ": positions or orientations do not have ", c.frames, " frames");
  const auto& names = bvh_joint_names();
  const auto& parents = model::segment_parents();
  const model::Offsets& off = c.offsets;
  write_text_atomically(path, "write_bvh", [&](std::ostream& f) {
    std::vector<int> order;  // depth-first: the order of the MOTION columns
    char buf[160];
    std::function<void(int, int)> joint = [&](int j, int depth) {
      const std::string ind(size_t(depth) * 2, ' ');
      order.push_back(j);
      f << ind << (j == 0 ? "ROOT " : "JOINT ") << names[size_t(j)] << "\n" << ind << "{\n";
      const Vec3 o = j == 0 ? Vec3(Vec3::Zero()) : Vec3(off.row(j).transpose() * 100.0);
      std::snprintf(buf, sizeof buf, "%s  OFFSET %.6f %.6f %.6f\n", ind.c_str(), o.x(), o.y(), o.z());
      f << buf;
      f << ind << "  CHANNELS " << (j == 0 ? "6 Xposition Yposition Zposition " : "3 ") << "Zrotation Xrotation Yrotation\n";
      bool leaf = true;
      for (int k = 0; k < J; ++k)
        if (parents[size_t(k)] == j) joint(k, depth + 1), leaf = false;
      if (leaf) {
        // End sites carry no data; they give viewers a bone to draw for the last segment:
        // on along the segment's own offset direction (up for the head), 8 cm.
        Vec3 e = j == model::Head ? Vec3(0, 1, 0) : Vec3(off.row(j).transpose());
        e = e.norm() > 1e-9 ? Vec3(e.normalized() * 8.0) : Vec3(0, 8.0, 0);
        std::snprintf(buf, sizeof buf, "%s  End Site\n%s  {\n%s    OFFSET %.6f %.6f %.6f\n%s  }\n", ind.c_str(),
                      ind.c_str(), ind.c_str(), e.x(), e.y(), e.z(), ind.c_str());
        f << buf;
      }
      f << ind << "}\n";
    };
    f << "HIERARCHY\n";
    joint(0, 0);
    std::snprintf(buf, sizeof buf, "MOTION\nFrames: %lld\nFrame Time: %.9f\n", static_cast<long long>(c.frames),
                  1.0 / c.fps);
    f << buf;
    std::vector<Vec3> prev(size_t(J), Vec3::Zero());
    for (int64_t t = 0; t < c.frames; ++t) {
      model::Rotations G;
      for (int j = 0; j < J; ++j) G[size_t(j)] = c.rot(t, j);
      const model::Rotations L = model::global_to_local(G);
      const Vec3 root = c.pos(t, 0) * 100.0;
      std::snprintf(buf, sizeof buf, "%.5f %.5f %.5f", root.x(), root.y(), root.z());
      f << buf;
      for (int j : order) {
        const Vec3 e = euler_zxy(L[size_t(j)], prev[size_t(j)]);
        prev[size_t(j)] = e;
        std::snprintf(buf, sizeof buf, " %.5f %.5f %.5f", e[0] * kDeg, e[1] * kDeg, e[2] * kDeg);
        f << buf;
      }
      f << "\n";
    }
  });
}

void export_file(const std::string& path, const Clip& clip, const MvnxExportOptions& opt) {
  std::string ext = path.substr(path.find_last_of('.') == std::string::npos ? path.size() : path.find_last_of('.'));
  for (char& ch : ext) ch = char(std::tolower(static_cast<unsigned char>(ch)));
  if (ext == ".mvnx") return write_mvnx(path, clip, opt);
  if (ext == ".bvh") return write_bvh(path, clip);
  DIVA_FAIL("export_file: ", path, ": unknown extension '", ext, "', expected .mvnx or .bvh");
}

}  // namespace diva::data
