// MVNX import with expat: a SAX parser, so a file of any size is read in fixed chunks and
// only the channels we keep are stored. Elements may carry a namespace prefix; we match
// on the local name.
#include <expat.h>

#include <algorithm>
#include <cctype>
#include <cerrno>
#include <cstdlib>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <memory>

#include "data/derive.h"
#include "data/import.h"
#include "nn/error.h"

namespace diva::data {

using model::kNumSegments;

namespace {

// A small integer attribute (a version, an index): the number, or -1 when the text is not
// one or is out of int range (std::atoi's overflow is undefined).
int small_int(const char* s) {
  char* end = nullptr;
  errno = 0;
  const long v = std::strtol(s, &end, 10);
  return end != s && errno == 0 && v >= -1000000 && v <= 1000000 ? int(v) : -1;
}

std::string local_name(const char* n) {
  const char* c = std::strrchr(n, ':');
  return c ? c + 1 : n;
}

const char* attr(const char** atts, const char* key) {
  for (int i = 0; atts[i]; i += 2)
    if (local_name(atts[i]) == key) return atts[i + 1];
  return nullptr;
}

std::string lower(std::string s) {
  for (char& c : s) c = char(std::tolower(static_cast<unsigned char>(c)));
  return s;
}

struct MvnxParser {
  std::string path;
  ImportOptions opt;
  XML_Parser xml = nullptr;
  std::string error;  // first error; parsing stops

  // Header.
  int version = 0;
  double fps = 0;
  std::string subject_label, configuration;
  std::vector<int> seg_map;            // file segment order -> our index (-1 unused)
  std::vector<std::string> sensor_labels;
  std::vector<int> contact_map;        // file contact index -> heel_toe index (-1 unknown)
  bool in_segments = false, in_sensors = false, in_contact_def = false, in_frames = false;

  // Current frame.
  bool in_frame = false;
  std::string frame_type;
  std::string field;     // element whose text we collect
  std::string text;
  std::vector<double> ori, pos, acc, contacts;
  bool have_ori = false, have_pos = false, have_acc = false, have_contacts = false;

  // Output (raw rate).
  int64_t normal_frames = 0;
  std::vector<double> positions, orientations, free_acc;  // trackers only for acc
  std::vector<uint8_t> heel_toe;
  bool any_acc = true, any_contacts = true;
  int calibration_frames = 0;
  std::vector<double> tpose_ori, tpose_pos;  // the `tpose` calibration frame, file order, Xsens axes
  int tracker_sensor[3] = {-1, -1, -1};

  void fail(const std::string& msg) {
    if (error.empty()) {
      error = path + ": line " + std::to_string(XML_GetCurrentLineNumber(xml)) + ": " + msg;
      XML_StopParser(xml, XML_FALSE);
    }
  }

  static std::vector<double> numbers(const std::string& s) {
    std::vector<double> v;
    const char* p = s.c_str();
    char* end = nullptr;
    for (;;) {
      while (*p && std::isspace(static_cast<unsigned char>(*p))) ++p;
      if (!*p) break;
      const double x = std::strtod(p, &end);
      if (end == p) return {std::nan("")};  // not a number: caller reports
      v.push_back(x);
      p = end;
    }
    return v;
  }

  void start(const char* name_c, const char** atts) {
    const std::string name = local_name(name_c);
    if (name == "mvnx") {
      const char* v = attr(atts, "version");
      version = v ? small_int(v) : 0;
      if (version != 3 && version != 4) fail(std::string("MVNX version '") + (v ? v : "") + "', expected 3 or 4");
    } else if (name == "subject") {
      const char* fr = attr(atts, "frameRate");
      if (!fr) return fail("<subject> has no frameRate attribute");
      fps = std::atof(fr);
      if (!(fps > 0 && fps <= 1e5)) fail(std::string("frameRate '") + fr + "' is not a positive rate (at most 100 kHz)");
      if (const char* l = attr(atts, "label")) subject_label = l;
      if (const char* c = attr(atts, "configuration")) configuration = c;
    } else if (name == "segments") {
      in_segments = true;
    } else if (name == "segment" && in_segments) {
      const char* l = attr(atts, "label");
      seg_map.push_back(l ? model::segment_index(l) : -1);
    } else if (name == "sensors") {
      in_sensors = true;
    } else if (name == "sensor" && in_sensors) {
      const char* l = attr(atts, "label");
      sensor_labels.push_back(l ? l : "");
    } else if (name == "footContactDefinition") {
      in_contact_def = true;
    } else if (name == "contactDefinition" && in_contact_def) {
      const char* l = attr(atts, "label");
      const char* ix = attr(atts, "index");
      const int i = ix ? small_int(ix) : int(contact_map.size());
      if (i < 0 || i > 64) return fail("contactDefinition index out of range");
      if (int(contact_map.size()) <= i) contact_map.resize(size_t(i) + 1, -1);
      const auto& names = heel_toe_names();
      const auto it = std::find(names.begin(), names.end(), l ? l : "");
      contact_map[size_t(i)] = it == names.end() ? -1 : int(it - names.begin());
    } else if (name == "frames") {
      in_frames = true;
      begin_data();
    } else if (name == "frame" && in_frames) {
      in_frame = true;
      const char* t = attr(atts, "type");
      frame_type = t ? t : "normal";
      have_ori = have_pos = have_acc = have_contacts = false;
    } else if (in_frame && (name == "orientation" || name == "position" || name == "sensorFreeAcceleration" ||
                            name == "footContacts")) {
      field = name;
      text.clear();
    }
  }

  void begin_data() {
    if (seg_map.size() != size_t(kNumSegments))
      return fail("found " + std::to_string(seg_map.size()) + " <segment>s, expected the 23 Xsens segments");
    std::vector<bool> seen(kNumSegments, false);
    for (size_t i = 0; i < seg_map.size(); ++i) {
      if (seg_map[i] < 0) return fail("segment " + std::to_string(i) + " has a label that is not an Xsens segment name");
      if (seen[size_t(seg_map[i])]) return fail("segment " + std::string(model::segment_names()[size_t(seg_map[i])]) + " listed twice");
      seen[size_t(seg_map[i])] = true;
    }
    const std::string cfg = lower(configuration);
    if ((cfg.find("upperbody") != std::string::npos || cfg.find("lowerbody") != std::string::npos) && !opt.allow_partial)
      return fail("configuration '" + configuration +
                  "' is not full-body ground truth; pass --allow-partial to import it anyway");
    for (int k = 0; k < 3; ++k) {
      const auto it = std::find(sensor_labels.begin(), sensor_labels.end(), std::string(model::tracker_names()[k]));
      tracker_sensor[k] = it == sensor_labels.end() ? -1 : int(it - sensor_labels.begin());
    }
  }

  void chars(const char* s, int len) {
    if (!field.empty()) {
      if (text.size() + size_t(len) > (size_t(1) << 20)) return fail("element <" + field + "> is larger than 1 MB");
      text.append(s, size_t(len));
    }
  }

  void end(const char* name_c) {
    const std::string name = local_name(name_c);
    if (!field.empty() && name == field) {
      std::vector<double> v = numbers(text);
      if (!v.empty() && std::isnan(v[0])) return fail("<" + field + "> holds something that is not a number");
      if (field == "orientation") ori = std::move(v), have_ori = true;
      else if (field == "position") pos = std::move(v), have_pos = true;
      else if (field == "sensorFreeAcceleration") acc = std::move(v), have_acc = true;
      else contacts = std::move(v), have_contacts = true;
      field.clear();
    } else if (name == "frame" && in_frame) {
      in_frame = false;
      end_frame();
    } else if (name == "segments") {
      in_segments = false;
    } else if (name == "sensors") {
      in_sensors = false;
    } else if (name == "footContactDefinition") {
      in_contact_def = false;
    } else if (name == "frames") {
      in_frames = false;
    }
  }

  void end_frame() {
    if (frame_type != "normal") {  // identity, tpose, tpose-isb, npose: calibration frames
      ++calibration_frames;
      if (frame_type == "tpose") {
        if (!have_ori || ori.size() != size_t(kNumSegments) * 4 || !have_pos || pos.size() != size_t(kNumSegments) * 3)
          return fail("the tpose frame needs <orientation> (23 x 4) and <position> (23 x 3)");
        tpose_ori = ori, tpose_pos = pos;
      }
      return;
    }
    const std::string at = "frame " + std::to_string(normal_frames);
    if (!have_ori || ori.size() != size_t(kNumSegments) * 4)
      return fail(at + ": <orientation> has " + std::to_string(have_ori ? ori.size() : 0) + " values, expected 23 x 4");
    if (!have_pos || pos.size() != size_t(kNumSegments) * 3)
      return fail(at + ": <position> has " + std::to_string(have_pos ? pos.size() : 0) + " values, expected 23 x 3");
    const size_t T0 = positions.size() / (kNumSegments * 3);
    positions.resize(positions.size() + kNumSegments * 3);
    orientations.resize(orientations.size() + kNumSegments * 4);
    for (int i = 0; i < kNumSegments; ++i) {
      const int j = seg_map[size_t(i)];
      const Vec3 p = model::xsens_to_yup(Vec3(pos[size_t(i) * 3], pos[size_t(i) * 3 + 1], pos[size_t(i) * 3 + 2]));
      const Quat q = model::xsens_to_yup(
          Quat(ori[size_t(i) * 4], ori[size_t(i) * 4 + 1], ori[size_t(i) * 4 + 2], ori[size_t(i) * 4 + 3]));
      for (int d = 0; d < 3; ++d) positions[(T0 * kNumSegments + size_t(j)) * 3 + size_t(d)] = p[d];
      for (int d = 0; d < 4; ++d) orientations[(T0 * kNumSegments + size_t(j)) * 4 + size_t(d)] = q[d];
    }
    // Free acceleration of the three trackers (when every one of them is there).
    const bool acc_ok = have_acc && acc.size() == sensor_labels.size() * 3 && tracker_sensor[0] >= 0 &&
                        tracker_sensor[1] >= 0 && tracker_sensor[2] >= 0;
    if (have_acc && acc.size() != sensor_labels.size() * 3)
      return fail(at + ": <sensorFreeAcceleration> has " + std::to_string(acc.size()) + " values, expected " +
                  std::to_string(sensor_labels.size()) + " sensors x 3");
    any_acc = any_acc && acc_ok;
    for (int k = 0; k < 3; ++k) {
      Vec3 a = Vec3::Zero();
      if (acc_ok) {
        const size_t s = size_t(tracker_sensor[k]) * 3;
        a = model::xsens_to_yup(Vec3(acc[s], acc[s + 1], acc[s + 2]));
      }
      for (int d = 0; d < 3; ++d) free_acc.push_back(a[d]);
    }
    const bool contacts_ok = have_contacts && !contact_map.empty() && contacts.size() == contact_map.size();
    if (have_contacts && contacts.size() != contact_map.size())
      return fail(at + ": <footContacts> has " + std::to_string(contacts.size()) + " values, <footContactDefinition> " +
                  std::to_string(contact_map.size()));
    any_contacts = any_contacts && contacts_ok;
    uint8_t ht[4] = {0, 0, 0, 0};
    if (contacts_ok)
      for (size_t i = 0; i < contacts.size(); ++i)
        if (contact_map[i] >= 0) ht[contact_map[i]] = contacts[i] > 0.5 ? 1 : 0;
    heel_toe.insert(heel_toe.end(), ht, ht + 4);
    ++normal_frames;
  }
};

// A rotation with every entry in {-1, 0, 1}: the axis permutation nearest R, column by column.
Mat3 nearest_axis_frame(const Mat3& R) {
  Mat3 C = Mat3::Zero();
  int used = -1;
  for (int col = 0; col < 2; ++col) {
    int best = -1;
    for (int r = 0; r < 3; ++r)
      if (r != used && (best < 0 || std::abs(R(r, col)) > std::abs(R(best, col)))) best = r;
    C(best, col) = R(best, col) < 0 ? -1.0 : 1.0;
    used = best;
  }
  C.col(2) = C.col(0).cross(C.col(1));
  return C;
}

// The constant body-frame rotation C_j of each segment, R_file = R_v4 C_j, from a T-pose
// frame: there R_v4 is the subject's heading (the left-right line through the hips and
// shoulders), so C_j is R_heading^T R_tpose snapped to the nearest axis permutation (the
// conventions differ by quarter turns; the subject's T-pose by a few degrees).
std::vector<Mat3> frames_from_tpose(const std::vector<Quat>& q, const std::vector<Vec3>& p, const std::string& path) {
  using namespace model;
  Vec3 left = p[LeftUpperLeg] - p[RightUpperLeg] + p[LeftUpperArm] - p[RightUpperArm];
  left.y() = 0;
  DIVA_CHECK(left.norm() > 0.05, "import_mvnx: ", path, ": the tpose frame's hips and shoulders are not side by side");
  const Mat3 H = rot_y(std::atan2(-left.z(), left.x()));  // rot_y(h) (1, 0, 0) = left
  std::vector<Mat3> C(kNumSegments);
  for (int j = 0; j < kNumSegments; ++j) {
    const Mat3 raw = H.transpose() * quat_to_matrix(q[size_t(j)]);
    C[size_t(j)] = nearest_axis_frame(raw);
    const double off = rotation_angle_between(raw, C[size_t(j)]) * 180.0 / 3.14159265358979323846;
    DIVA_CHECK(off < 35.0, "import_mvnx: ", path, ": the tpose frame's ", segment_names()[size_t(j)], " is ", off,
               " degrees from any quarter-turn frame; is it a T-pose?");
  }
  return C;
}

void XMLCALL on_start(void* u, const char* name, const char** atts) { static_cast<MvnxParser*>(u)->start(name, atts); }
void XMLCALL on_end(void* u, const char* name) { static_cast<MvnxParser*>(u)->end(name); }
void XMLCALL on_chars(void* u, const char* s, int len) { static_cast<MvnxParser*>(u)->chars(s, len); }

}  // namespace

Clip import_mvnx(const std::string& path, const ImportOptions& opt, ImportReport* report) {
  std::unique_ptr<FILE, int (*)(FILE*)> f(std::fopen(path.c_str(), "rb"), &std::fclose);
  DIVA_CHECK(f != nullptr, "import_mvnx: cannot open ", path);
  MvnxParser p;
  p.path = path;
  p.opt = opt;
  std::unique_ptr<std::remove_pointer_t<XML_Parser>, void (*)(XML_Parser)> xml(XML_ParserCreate(nullptr), &XML_ParserFree);
  DIVA_CHECK(xml != nullptr, "import_mvnx: cannot create the XML parser");
  p.xml = xml.get();
  XML_SetUserData(p.xml, &p);
  XML_SetElementHandler(p.xml, on_start, on_end);
  XML_SetCharacterDataHandler(p.xml, on_chars);
  std::vector<char> buf(size_t(1) << 20);  // 1 MB chunks: memory does not grow with the file
  for (;;) {
    const size_t n = std::fread(buf.data(), 1, buf.size(), f.get());
    const bool last = n < buf.size();
    if (XML_Parse(p.xml, buf.data(), int(n), last) == XML_STATUS_ERROR) {
      if (!p.error.empty()) DIVA_FAIL("import_mvnx: ", p.error);  // stopped by a content check
      DIVA_FAIL("import_mvnx: ", path, ": malformed XML at line ", XML_GetCurrentLineNumber(p.xml), ": ",
                XML_ErrorString(XML_GetErrorCode(p.xml)));
    }
    DIVA_CHECK(p.error.empty(), "import_mvnx: ", p.error);
    if (last) break;
  }
  DIVA_CHECK(p.version != 0, "import_mvnx: ", path, ": no <mvnx version=...> root element");
  DIVA_CHECK(p.fps > 0, "import_mvnx: ", path, ": no <subject frameRate=...>");
  DIVA_CHECK(p.normal_frames >= 2, "import_mvnx: ", path, ": ", p.normal_frames,
             " normal frames, need at least 2");

  ImportReport rep;
  rep.mvnx_version = p.version;
  const int64_t T = p.normal_frames;
  Clip c;
  c.name = path.substr(path.find_last_of('/') + 1);
  c.source = "mvnx";
  c.fps = p.fps;
  c.subject_id = !opt.subject_id.empty() ? opt.subject_id : (p.subject_label.empty() ? "unknown" : p.subject_label);
  c.subject_height = opt.subject_height;
  c.resize(T, {"Head", "LeftHand", "RightHand"});
  c.category_names = {opt.category};
  c.positions = std::move(p.positions);
  c.orientations = std::move(p.orientations);
  if (p.any_acc) c.free_acc = std::move(p.free_acc);
  c.heel_toe = std::move(p.heel_toe);
  const std::string cfg = lower(p.configuration);
  c.partial_body = cfg.find("upperbody") != std::string::npos || cfg.find("lowerbody") != std::string::npos;
  if (c.partial_body) rep.notes.push_back("configuration " + p.configuration + " imported with --allow-partial: the clip "
                                          "records it (partial_body), its missing half is not ground truth");
  if (p.version == 3) {
    DIVA_CHECK(!p.tpose_ori.empty(), "import_mvnx: ", path, ": an MVNX v3 file needs its tpose calibration frame to map "
               "its segment frames onto MVN v4's (none found)");
    std::vector<Quat> tq(kNumSegments);
    std::vector<Vec3> tp(kNumSegments);
    for (int i = 0; i < kNumSegments; ++i) {
      const int j = p.seg_map[size_t(i)];
      tq[size_t(j)] = model::xsens_to_yup(Quat(p.tpose_ori[size_t(i) * 4], p.tpose_ori[size_t(i) * 4 + 1],
                                               p.tpose_ori[size_t(i) * 4 + 2], p.tpose_ori[size_t(i) * 4 + 3]));
      tp[size_t(j)] = model::xsens_to_yup(Vec3(p.tpose_pos[size_t(i) * 3], p.tpose_pos[size_t(i) * 3 + 1],
                                               p.tpose_pos[size_t(i) * 3 + 2]));
    }
    const std::vector<Mat3> C = frames_from_tpose(tq, tp, path);
    int changed = 0;
    for (int j = 0; j < kNumSegments; ++j) changed += !C[size_t(j)].isIdentity(1e-9);
    for (int64_t t = 0; t < T; ++t)
      for (int j = 0; j < kNumSegments; ++j)
        c.set_quat(t, j, model::matrix_to_quat(Mat3(c.rot(t, j) * C[size_t(j)].transpose())));
    rep.notes.push_back("MVNX v3: " + std::to_string(changed) + " segment frames re-expressed in MVN v4's, read from "
                        "the file's tpose frame");
  }
  finish_import(c, p.any_acc, p.any_contacts, opt, rep, "import_mvnx " + path);
  if (p.calibration_frames > 0)
    rep.notes.push_back(std::to_string(p.calibration_frames) +
                        " MVN calibration frames (identity/tpose/npose) skipped: they are not the six DivaTrack "
                        "calibration poses");
  if (report) *report = rep;
  return c;
}

}  // namespace diva::data
