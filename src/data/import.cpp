// What every importer shares: the rigid fit, resampling and derived channels
// (finish_import), dispatch by extension, and conversion to a clip file.
#include <cctype>
#include <cmath>
#include <cstdio>
#include <filesystem>

#include "data/derive.h"
#include "data/import.h"
#include "nn/error.h"

namespace diva::data {

namespace {
std::string fixed(double v, int digits) {
  char b[48];
  std::snprintf(b, sizeof b, "%.*f", digits, v);
  return b;
}
}  // namespace

void finish_import(Clip& c, bool acc_measured, bool contacts_measured, const ImportOptions& opt, ImportReport& rep,
                   const std::string& where) {
  const auto& names = model::segment_names();
  rep.rigid = fit_rigid_skeleton(c);
  rep.notes.push_back("rigid skeleton: forward kinematics from the orientations and the fitted bone offsets reproduces "
                      "every recorded position within " + fixed(rep.rigid.max_residual * 1000, 3) + " mm (worst " +
                      std::string(names[size_t(rep.rigid.residual_segment)]) + ", frame " +
                      std::to_string(rep.rigid.residual_frame) + "); bone lengths varied by up to " +
                      fixed(rep.rigid.max_length_spread * 1000, 2) + " mm (" +
                      std::string(names[size_t(rep.rigid.spread_segment)]) +
                      "); positions re-solved on the median skeleton");
  if (contacts_measured)
    for (int64_t t = 0; t < c.frames; ++t)
      for (int f = 0; f < 2; ++f)
        c.contacts[size_t(t) * 2 + f] = c.heel_toe[size_t(t) * 4 + 2 * f] | c.heel_toe[size_t(t) * 4 + 2 * f + 1];
  if (opt.target_fps > 0 && std::abs(opt.target_fps - c.fps) > 1e-9) {
    const double from = c.fps;
    c = resample_clip(c, opt.target_fps);
    rep.notes.push_back("resampled " + fixed(from, 3) + " Hz -> " + fixed(c.fps, 3) + " Hz (" + std::to_string(c.frames) +
                        " frames; pelvis position linear, orientations slerp, positions by forward kinematics" +
                        (acc_measured ? std::string(", accelerations averaged over each output interval or interpolated")
                                      : std::string()) + ")");
  }
  if (!acc_measured) {
    const std::vector<DerivedAcc> d = derive_free_acc(c);
    rep.notes.push_back("no measured free acceleration for Head, LeftHand and RightHand: derived from the positions by a "
                        "Savitzky-Golay second derivative (no impact transients): " + describe(d, c.fps));
  }
  if (!contacts_measured) {
    derive_contacts(c);
    rep.notes.push_back("no foot contacts in the file: contacts derived from foot height and speed");
  }
  validate_clip(c, where);
}

Clip import_file(const std::string& path, const ImportOptions& opt, ImportReport* report) {
  std::string ext = path.substr(path.find_last_of('.') == std::string::npos ? path.size() : path.find_last_of('.'));
  for (char& ch : ext) ch = char(std::tolower(static_cast<unsigned char>(ch)));
  if (ext == ".mvnx") return import_mvnx(path, opt, report);
  if (ext == ".bvh") return import_bvh(path, opt, report);
  DIVA_FAIL("import_file: ", path, ": unknown extension '", ext, "', expected .mvnx or .bvh");
}

Clip convert_file(const std::string& input, const std::string& output, const ImportOptions& opt, ImportReport* report) {
  namespace fs = std::filesystem;
  std::error_code ec;
  const bool same = fs::exists(output) ? fs::equivalent(input, output, ec)
                                       : fs::weakly_canonical(input, ec) == fs::weakly_canonical(output, ec);
  DIVA_CHECK(!same, "convert: the output ", output, " is the input file; refusing to overwrite the recording (give a "
             ".h5 path)");
  const Clip c = import_file(input, opt, report);
  write_clip(output, c);
  return c;
}

}  // namespace diva::data
