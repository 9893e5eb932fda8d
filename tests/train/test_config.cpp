// Training config and its key tables (the model's and the trainer's): values, defaults,
// round trip, and errors that name the key, the file and the line. (The TOML reader alone:
// tests/nn/test_toml.cpp.)
#include <catch2/catch.hpp>

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <limits>
#include <set>
#include <sstream>

#include "data/features.h"
#include "model/model_config.h"
#include "model/model_file.h"
#include "support/helpers.h"
#include "train/config.h"
#include "train/config_keys.h"

using diva::test::error_of;

using namespace diva;
using namespace diva::train;

TEST_CASE("config: unknown keys and bad values are named", "[config]") {
  const std::string unk = error_of([] { TrainConfig::from_toml(nn::Toml::parse("[train]\nstpes = 5\n", "bad.toml")); });
  CHECK(unk.find("bad.toml") != std::string::npos);
  CHECK(unk.find("unknown key 'train.stpes' (line 2)") != std::string::npos);
  const std::string val = error_of([] { TrainConfig::from_toml(nn::Toml::parse("[model]\ndim = 30\nheads = 8\n", "b.toml")); });
  CHECK(val.find("model.dim") != std::string::npos);
  CHECK(error_of([] { TrainConfig::from_toml(nn::Toml::parse("[optim]\nschedule = \"linear\"\n", "b.toml")); })
            .find("optim.schedule") != std::string::npos);
  CHECK(error_of([] { TrainConfig::from_toml(nn::Toml::parse("[cvae]\nupper_source = \"gt\"\n", "b.toml")); })
            .find("cvae.upper_source") != std::string::npos);
  CHECK(error_of([] { TrainConfig::from_toml(nn::Toml::parse("[train]\nbatch = 0\n", "b.toml")); }).find("train.batch") !=
        std::string::npos);
  // Upper bounds: a checkpoint's stored config comes from its file (issue 18).
  for (const char* text : {"[model]\ndim = 131072\nheads = 8\n", "[model]\nlayers = 5000\n", "[model]\nff = 2000000\n",
                           "[model]\nframes = 5000\n", "[model]\ndec_kernel = 61\n", "[calib]\nhidden = 2000000\n"}) {
    const std::string e = error_of([&] { TrainConfig::from_toml(nn::Toml::parse(text, "b.toml")); });
    INFO(text);
    CHECK(e.find("must be") != std::string::npos);
  }
}

TEST_CASE("config: defaults follow the paper, and the dump round-trips", "[config]") {
  TrainConfig c = TrainConfig::from_toml(nn::Toml::parse("", "empty"));
  CHECK(c.model.net.dim == 256);
  CHECK(c.model.net.heads == 8);
  CHECK(c.model.net.layers == 3);
  CHECK(c.model.net.frames == 29);
  CHECK(c.loss.vel == 0.1);
  CHECK(c.loss.consist == 1e-5);
  CHECK(c.optim.lr == 1e-4);
  CHECK(c.train.batch == 256);
  CHECK(c.cvae.prev_dropout == 0.9);
  nn::Toml t = nn::Toml::parse("name = \"x\"\n[model]\ndim = 32\nheads = 4\n[optim]\nschedule = \"cosine\"\nwarmup_steps = 10\n", "x");
  TrainConfig a = TrainConfig::from_toml(t);
  TrainConfig b = TrainConfig::from_toml(nn::Toml::parse(a.to_toml(), "dump"));
  CHECK(a.to_toml() == b.to_toml());
  CHECK(b.model.net.dim == 32);
  CHECK(b.optim.schedule.kind == nn::LrSchedule::Kind::Cosine);
  CHECK(b.lr_schedule().kind == nn::LrSchedule::Kind::Cosine);
  CHECK(b.lr_schedule().total_steps == b.train.steps);
  CHECK(b.lr_schedule().base_lr == b.optim.lr);
  // Command-line overrides.
  nn::Toml o = nn::Toml::parse(a.to_toml(), "dump");
  o.set_from_string("train.steps=12");
  CHECK(TrainConfig::from_toml(o).train.steps == 12);
}

TEST_CASE("config: [augment] keys default to off, parse, round-trip and are checked", "[config]") {
  CHECK(!TrainConfig::from_toml(nn::Toml::parse("", "empty")).augment.any());
  const TrainConfig a = TrainConfig::from_toml(nn::Toml::parse(
      "[augment]\npos_noise = 0.002\nrot_noise_deg = 1\nimu_noise = 0.3\nimu_bias = 0.2\ngravity_tilt_deg = 2\n"
      "latency_frames = 2\nwrist_offset = 0.08\nimu_heading_deg = 10\n",
      "aug.toml"));
  CHECK(a.augment.pos_noise == 0.002);
  CHECK(a.augment.latency_frames == 2);
  CHECK(a.augment.imu_heading_deg == 10);
  const TrainConfig b = TrainConfig::from_toml(nn::Toml::parse(a.to_toml(), "dump"));
  CHECK(b.augment.describe() == a.augment.describe());
  CHECK(error_of([] { TrainConfig::from_toml(nn::Toml::parse("[augment]\nimu_bias = -1\n", "b.toml")); })
            .find("augment.imu_bias") != std::string::npos);
  CHECK(error_of([] { TrainConfig::from_toml(nn::Toml::parse("[augment]\nwrist_offset = 2\n", "b.toml")); })
            .find("b.toml:2: key 'augment.wrist_offset' must be in [0, 1], got 2") != std::string::npos);
  CHECK(error_of([] { TrainConfig::from_toml(nn::Toml::parse("[augment]\nlatency_frames = 1.5\n", "b.toml")); })
            .find("whole number") != std::string::npos);
  CHECK(error_of([] { TrainConfig::from_toml(nn::Toml::parse("[augment]\nheading = 1\n", "b.toml")); })
            .find("unknown key 'augment.heading'") != std::string::npos);
}

TEST_CASE("config: the shipped configs load", "[config]") {
  for (const char* f :
       {"paper.toml", "quick.toml", "ci.toml", "shipped.toml", "ablation.toml", "ablations/blend.toml",
        "ablations/blend_weights.toml", "ablations/rollout.toml", "ablations/no_contacts.toml",
        "ablations/accel_none.toml", "ablations/accel_fd.toml", "ablations/proj_only.toml", "ablations/traj_only.toml",
        "ablations/traj_nofallback.toml", "ablations/avatarposer.toml", "ablations/regress.toml"}) {
    INFO(f);
    TrainConfig c = TrainConfig::load(std::string(DIVA_SOURCE_DIR) + "/configs/" + f);
    CHECK(c.train.steps > 0);
  }
}

TEST_CASE("config: model.arch, model.blend, model.streams, data.accel and the rollout keys round-trip", "[config]") {
  TrainConfig c = TrainConfig::from_toml(nn::Toml::parse(
      "[model]\narch = \"avatarposer\"\nblend = \"weights\"\n[data]\naccel = \"finite_diff\"\ntraj_fallback = false\n", "x"));
  CHECK(c.model.net.arch == model::Arch::AvatarPoser);
  CHECK(c.model.net.blend == model::BlendForm::Weights);
  CHECK(c.model.features.accel == model::AccelSource::FiniteDiff);
  CHECK_FALSE(c.model.features.traj_fallback);
  CHECK_FALSE(c.model.features.traj_fallback);
  CHECK(c.model.features.accel == model::AccelSource::FiniteDiff);
  TrainConfig d = TrainConfig::from_toml(nn::Toml::parse(c.to_toml(), "dump"));
  CHECK(d.model.net.arch == model::Arch::AvatarPoser);
  CHECK(d.model.net.blend == model::BlendForm::Weights);
  CHECK(d.model.features.accel == model::AccelSource::FiniteDiff);
  CHECK_FALSE(d.model.features.traj_fallback);
  TrainConfig r = TrainConfig::from_toml(nn::Toml::parse(
      "[model]\nstreams = \"traj\"\n[cvae]\nprev_rollout = 0.5\nprev_rollout_windows = 3\nprev_rollout_ramp = 100\n", "r"));
  TrainConfig r2 = TrainConfig::from_toml(nn::Toml::parse(r.to_toml(), "dump"));
  CHECK(r2.model.net.streams == model::Streams::Traj);
  CHECK(r2.cvae.prev_rollout == 0.5);
  CHECK(r2.cvae.prev_rollout_windows == 3);
  CHECK(r2.cvae.prev_rollout_ramp == 100);
  // The ramp: linear from 0 to prev_rollout over its steps, then constant.
  CHECK(r2.cvae.rollout_prob(0) == 0.0);
  CHECK(r2.cvae.rollout_prob(50) == Approx(0.25));
  CHECK(r2.cvae.rollout_prob(100) == 0.5);
  CHECK(r2.cvae.rollout_prob(5000) == 0.5);
  const TrainConfig def = TrainConfig::from_toml(nn::Toml::parse("", "empty"));
  CHECK(def.model.net.arch == model::Arch::DivaTrack);
  CHECK(def.model.net.blend == model::BlendForm::Paper);  // the paper's B-Model
  CHECK(def.model.net.streams == model::Streams::Both);
  CHECK(def.model.features.accel == model::AccelSource::Imu);
  CHECK(def.model.features.traj_fallback);
  CHECK(def.cvae.prev_rollout == 0.0);
  CHECK(def.cvae.rollout_prob(1000) == 0.0);
  // The key model.blend replaced is still read (configs and checkpoints written before).
  CHECK(TrainConfig::from_toml(nn::Toml::parse("[model]\nblend_residual = true\n", "old")).model.net.blend == model::BlendForm::Residual);
  CHECK(TrainConfig::from_toml(nn::Toml::parse("[model]\nblend_residual = false\n", "old")).model.net.blend == model::BlendForm::Paper);
  CHECK(error_of([] { TrainConfig::from_toml(nn::Toml::parse("[model]\nblend_residual = true\nblend = \"weights\"\n", "both")); })
            .find("disagree") != std::string::npos);
  const std::string a = error_of([] { TrainConfig::from_toml(nn::Toml::parse("[model]\narch = \"poser\"\n", "b.toml")); });
  CHECK(a.find("b.toml:2: key 'model.arch' must be \"divatrack\", \"regress\" or \"avatarposer\", got \"poser\"") !=
        std::string::npos);
  CHECK(error_of([] { TrainConfig::from_toml(nn::Toml::parse("[model]\nblend = \"mean\"\n", "b.toml")); })
            .find("b.toml:2: key 'model.blend'") != std::string::npos);
  const std::string e = error_of([] { TrainConfig::from_toml(nn::Toml::parse("[data]\naccel = \"fd\"\n", "b.toml")); });
  CHECK(e.find("b.toml:2: key 'data.accel'") != std::string::npos);
  CHECK(e.find("\"imu\", \"finite_diff\" or \"none\"") != std::string::npos);
  CHECK(error_of([] { TrainConfig::from_toml(nn::Toml::parse("[cvae]\nprev_rollout = 1.5\n", "b.toml")); })
            .find("cvae.prev_rollout") != std::string::npos);
  CHECK(error_of([] { TrainConfig::from_toml(nn::Toml::parse("[model]\narch = \"regress\"\n[cvae]\nprev_rollout = 0.5\n", "b")); })
            .find("0 unless model.arch is \"divatrack\"") != std::string::npos);
  CHECK(error_of([] { TrainConfig::from_toml(nn::Toml::parse("[model]\narch = \"regress\"\nstreams = \"proj\"\n", "b")); })
            .find("model.streams") != std::string::npos);
}

TEST_CASE("toml: a config extends its base, its own keys win", "[config]") {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / "diva_toml_base";
  fs::remove_all(dir);
  fs::create_directories(dir / "sub");
  auto write = [](const fs::path& p, const std::string& text) { std::ofstream(p) << text; };
  write(dir / "base.toml", "name = \"base\"\n[train]\nsteps = 10\nbatch = 4\n");
  write(dir / "sub" / "child.toml", "base = \"../base.toml\"\nname = \"child\"\n[train]\nsteps = 20\n");
  nn::Toml t = nn::Toml::load((dir / "sub" / "child.toml").string());
  CHECK(t.get_string("name", "") == "child");
  CHECK(t.get_int("train.steps", 0) == 20);
  CHECK(t.get_int("train.batch", 0) == 4);
  CHECK(!t.has("base"));
  t.check_all_used();
  // A missing base, a base that is not a string, and a cycle are named.
  write(dir / "missing.toml", "base = \"nope.toml\"\n");
  CHECK(error_of([&] { nn::Toml::load((dir / "missing.toml").string()); }).find("nope.toml: cannot open config file") !=
        std::string::npos);
  write(dir / "num.toml", "base = 3\n");
  CHECK(error_of([&] { nn::Toml::load((dir / "num.toml").string()); }).find("'base' must be a \"string\"") != std::string::npos);
  write(dir / "loop.toml", "base = \"loop.toml\"\n");
  CHECK(error_of([&] { nn::Toml::load((dir / "loop.toml").string()); }).find("deeper than 8") != std::string::npos);
  // An unknown key in the child is reported against the child file.
  write(dir / "typo.toml", "base = \"base.toml\"\n[train]\nstpes = 1\n");
  const std::string u = error_of([&] { TrainConfig::load((dir / "typo.toml").string()); });
  CHECK(u.find("typo.toml") != std::string::npos);
  CHECK(u.find("unknown key 'train.stpes'") != std::string::npos);
  // A bad value inherited from the base names the base file and its line.
  write(dir / "badbase.toml", "[train]\nsteps = \"many\"\n");
  write(dir / "usesbad.toml", "base = \"badbase.toml\"\nname = \"x\"\n");
  const std::string b = error_of([&] { TrainConfig::load((dir / "usesbad.toml").string()); });
  CHECK(b.find("badbase.toml:2: key 'train.steps' must be an integer") != std::string::npos);
  fs::remove_all(dir);
}

// Found by fuzz_toml (issue 18): to_toml wrote strings unescaped, so a path holding a
// backslash read back as another path (and a stored config could fail to load); inf and
// nan passed the range checks (data.gen_hours = inf generated forever).
TEST_CASE("config: strings with escapes round-trip; inf, nan and control characters are refused", "[config]") {
  const std::string text = "name = \"a\\\\nb \\\"q\\\" #x\\tz\"\n[data]\ndir = \"C:\\\\data\\\\\"  # a comment\n";
  const TrainConfig c = TrainConfig::from_toml(nn::Toml::parse(text, "esc.toml"));
  CHECK(c.model.name == "a\\nb \"q\" #x\tz");
  CHECK(c.data.dir == "C:\\data\\");
  const TrainConfig r = TrainConfig::from_toml(nn::Toml::parse(c.to_toml(), "to_toml"));
  CHECK(r.model.name == c.model.name);
  CHECK(r.data.dir == c.data.dir);
  CHECK(r.to_toml() == c.to_toml());
  for (const char* bad : {"[data]\ngen_hours = inf\n", "[optim]\nlr = nan\n", "[loss]\npose = inf\n"})
    CHECK(error_of([&] { TrainConfig::from_toml(nn::Toml::parse(bad, "b.toml")); }).find("must be a finite number") !=
          std::string::npos);
  CHECK(error_of([] { TrainConfig::from_toml(nn::Toml::parse(std::string("name = \"a\0b\"\n", 13), "b.toml")); })
            .find("control character 0") != std::string::npos);
  CHECK(error_of([] { nn::Toml::parse("name = \"a\"b\"\n", "b.toml"); }).find("unescaped quote") != std::string::npos);
}

// The key table (issue 17): reading, writing, validation and docs/CONFIG.md all come from it.
namespace {

// "[section]\nleaf = value\n" (the value on line 2), or "name = value\n" at the top level.
std::string assign(const ConfigKey& k, const std::string& value) {
  return k.section().empty() ? k.leaf() + " = " + value + "\n" : "[" + k.section() + "]\n" + k.leaf() + " = " + value + "\n";
}
std::string line_of(const ConfigKey& k, const std::string& file) { return file + (k.section().empty() ? ":1" : ":2"); }

// Values of k's type to try, as TOML text: inside, at and just past its bounds, awkward
// decimals, strings that need escapes, every name.
std::vector<std::string> candidates(const ConfigKey& k) {
  std::vector<std::string> out;
  switch (k.type) {
    case ConfigKey::Type::Integer:
      for (int64_t v : {k.int_lo + 1, k.int_hi, k.int_lo, k.int_lo / 2 + k.int_hi / 2})
        if (v >= k.int_lo && v <= k.int_hi) out.push_back(std::to_string(v));
      break;
    case ConfigKey::Type::Number: {
      const double lo = std::isfinite(k.num_lo) ? k.num_lo : -1000, hi = std::isfinite(k.num_hi) ? k.num_hi : 1000;
      // Written with all 17 digits here, not by number_text: the test must not trust the writer.
      for (double v : {lo + (hi - lo) / 3, lo + (hi - lo) * 0.7071067811865476, hi, std::nextafter(hi, lo), lo}) {
        char b[40];
        std::snprintf(b, sizeof b, "%.17g", v);
        out.push_back(b);
      }
      break;
    }
    case ConfigKey::Type::Boolean: out = {"true", "false"}; break;
    case ConfigKey::Type::String:
      if (k.names.empty()) out.push_back(nn::toml_string("C:\\runs\\ \"q\" #x\tz"));
      for (const std::string& n : k.names) out.push_back(nn::toml_string(n));
      break;
  }
  return out;
}

}  // namespace

TEST_CASE("config: docs/CONFIG.md is the one the key table generates", "[config]") {
  std::ifstream f(std::string(DIVA_SOURCE_DIR) + "/docs/CONFIG.md", std::ios::binary);
  REQUIRE(f.good());
  std::stringstream ss;
  ss << f.rdbuf();
  const std::string committed = ss.str(), generated = config_doc();
  if (committed != generated) {
    std::istringstream a(committed), b(generated);
    std::string la, lb;
    int line = 0;
    while (true) {
      ++line;
      const bool ga = bool(std::getline(a, la)), gb = bool(std::getline(b, lb));
      if (!ga && !gb) break;
      if (!ga || !gb || la != lb) {
        FAIL_CHECK("docs/CONFIG.md differs from the key table (src/train/config_keys.cpp) at line "
                   << line << "\n  committed: " << (ga ? la : "(end of file)") << "\n  generated: "
                   << (gb ? lb : "(end of file)") << "\n  regenerate it: divatrain config-doc > docs/CONFIG.md");
        break;
      }
    }
  }
  // Every key has its row, once.
  for (const ConfigKey& k : config_keys()) {
    const std::string row = "| `" + k.name + "` |";
    size_t n = 0;
    for (size_t at = generated.find(row); at != std::string::npos; at = generated.find(row, at + 1)) ++n;
    INFO(k.name);
    CHECK(n == 1u);
  }
}

TEST_CASE("config: the key table is whole: unique names, known sections, defaults allowed", "[config]") {
  std::set<std::string> names, sections;
  for (const ConfigSection& s : config_sections()) sections.insert(s.name);
  const TrainConfig def;
  for (const ConfigKey& k : config_keys()) {
    INFO(k.name);
    CHECK(names.insert(k.name).second);
    CHECK(sections.count(k.section()) == 1u);
    CHECK(!k.doc.empty());
    CHECK(k.ok(def));
    CHECK(bool(k.read));
    CHECK(bool(k.write));
    CHECK(bool(k.ok));
  }
  CHECK_NOTHROW(def.validate());
  // The struct's defaults are the defaults of a config with no keys.
  CHECK(TrainConfig::from_toml(nn::Toml::parse("", "empty")).to_toml() == def.to_toml());
  CHECK(config_key("model.dim").allowed() == "in [1, 65536]; a multiple of model.heads");
  CHECK(config_key("optim.lr").allowed() == "positive");
  CHECK(config_key("cvae.prev_dropout").allowed() == "in [0, 1)");
  CHECK(config_key("optim.optimizer").allowed() == "\"adam\" or \"adamw\"");
  CHECK(error_of([] { config_key("model.width"); }).find("no key 'model.width'") != std::string::npos);
}

TEST_CASE("config: every key round-trips exactly through to_toml", "[config]") {
  const TrainConfig def;
  int tried = 0, keys = 0;
  for (const ConfigKey& k : config_keys()) {
    if (k.legacy) continue;
    ++keys;
    INFO(k.name);
    // The first candidate that the key allows (all its rules too) and that is not the default.
    bool found = false;
    for (const std::string& v : candidates(k)) {
      TrainConfig c;
      try {
        c = TrainConfig::from_toml(nn::Toml::parse(assign(k, v), "set.toml"));
      } catch (const Error&) {
        continue;
      }
      if (k.write(c) == k.write(def)) continue;
      found = true;
      INFO(v);
      const std::string text = c.to_toml();
      const TrainConfig r = TrainConfig::from_toml(nn::Toml::parse(text, "to_toml"));
      CHECK(r.to_toml() == text);
      // The value read back from to_toml is the one given, exactly.
      if (k.type == ConfigKey::Type::Number)
        CHECK(std::strtod(k.write(r).c_str(), nullptr) == std::strtod(v.c_str(), nullptr));
      else
        CHECK(k.write(r) == v);
      // Only this key changed.
      for (const ConfigKey& o : config_keys())
        if (o.name != k.name && !o.legacy) CHECK(o.write(r) == o.write(def));
      break;
    }
    CHECK(found);
    tried += found;
  }
  CHECK(tried == keys);
  CHECK(keys > 60);
  // Doubles are written as the shortest text that reads back as the same double.
  for (double v : {0.1, 1e-5, 1.0 / 3, 2.5e-300, 123456789.125, 60.0, -0.0, 1e21})
    CHECK(std::strtod(nn::number_text(v).c_str(), nullptr) == v);
  CHECK(nn::number_text(0.1) == "0.1");
  CHECK(nn::number_text(1e-5) == "1e-05");
  CHECK(nn::number_text(60) == "60");
  CHECK(nn::number_text(180) == "180");
  CHECK(nn::number_text(1e-4) == "0.0001");
  CHECK(nn::number_text(1.0 / 3) == "0.3333333333333333");
}

TEST_CASE("config: the model's keys are lifted once, and the model's reader reads what the trainer's does", "[config]") {
  // Each key of the model's table (src/model) is in the trainer's table once, as it is.
  const std::vector<nn::ConfigKey<model::ModelConfig>>& mk = model::model_config_keys();
  for (const nn::ConfigKey<model::ModelConfig>& m : mk) {
    INFO(m.name);
    int n = 0;
    for (const ConfigKey& k : config_keys())
      if (k.name == m.name) {
        ++n;
        CHECK(k.type == m.type);
        CHECK(k.allowed() == m.allowed());
        CHECK(k.doc == m.doc);
        CHECK(k.legacy == m.legacy);
      }
    CHECK(n == 1);
  }
  CHECK(mk.size() >= 17);
  // Any value of a model key the trainer reads, ModelConfig::from_toml reads from the
  // written config the same: both bind the same fields (TrainConfig::model).
  int tried = 0;
  for (const nn::ConfigKey<model::ModelConfig>& m : mk) {
    if (m.legacy) continue;
    for (const std::string& v : candidates(config_key(m.name))) {
      INFO(m.name << " = " << v);
      TrainConfig c;
      try {
        c = TrainConfig::from_toml(nn::Toml::parse(assign(config_key(m.name), v), "set.toml"));
      } catch (const Error&) {
        continue;
      }
      ++tried;
      const model::ModelConfig r = model::ModelConfig::from_toml(nn::Toml::parse(c.to_toml(), "to_toml"));
      for (const nn::ConfigKey<model::ModelConfig>& o : mk)
        if (!o.legacy) CHECK(o.write(r) == o.write(c.model));
    }
  }
  CHECK(tried > 30);
}

TEST_CASE("config: a wrong type or a value out of range names the file, the line and the key", "[config]") {
  int out_of_range = 0;
  for (const ConfigKey& k : config_keys()) {
    if (k.legacy) continue;
    INFO(k.name);
    const std::string at = line_of(k, "t.toml") + ": key '" + k.name + "' must be ";
    const char* expected = k.type == ConfigKey::Type::Integer   ? "an integer, got string"
                           : k.type == ConfigKey::Type::Number  ? "a number, got string"
                           : k.type == ConfigKey::Type::Boolean ? "true or false, got string"
                                                                : "a \"string\", got integer";
    const std::string wrong = k.type == ConfigKey::Type::String ? "12" : "\"twelve\"";
    const std::string e = error_of([&] { TrainConfig::from_toml(nn::Toml::parse(assign(k, wrong), "t.toml")); });
    CHECK(e.find(at + expected) != std::string::npos);
    // Past each finite bound, and a name that is none of the key's.
    std::vector<std::string> bad;
    if (k.type == ConfigKey::Type::Integer) {
      if (k.int_hi < std::numeric_limits<int64_t>::max()) bad.push_back(std::to_string(k.int_hi + 1));
      if (k.int_lo > std::numeric_limits<int64_t>::min()) bad.push_back(std::to_string(k.int_lo - 1));
    } else if (k.type == ConfigKey::Type::Number) {
      if (std::isfinite(k.num_hi)) bad.push_back(nn::number_text(k.hi_open ? k.num_hi : k.num_hi + 1));
      if (std::isfinite(k.num_lo)) bad.push_back(nn::number_text(k.lo_open ? k.num_lo : k.num_lo - 1));
    } else if (!k.names.empty()) {
      bad.push_back("\"no_such_value\"");
    }
    for (const std::string& v : bad) {
      INFO(v);
      const std::string r = error_of([&] { TrainConfig::from_toml(nn::Toml::parse(assign(k, v), "t.toml")); });
      CHECK(r.find(at + k.allowed().substr(0, k.allowed().find(';'))) != std::string::npos);
      CHECK(r.find(", got ") != std::string::npos);
      ++out_of_range;
    }
  }
  CHECK(out_of_range > 80);
  // A rule between keys: named by the key, with what it must be and what it was.
  CHECK(error_of([] { TrainConfig::from_toml(nn::Toml::parse("[model]\ndim = 30\nheads = 8\n", "t.toml")); })
            .find("t.toml:2: key 'model.dim' must be in [1, 65536]; a multiple of model.heads, got 30") !=
        std::string::npos);
  CHECK(error_of([] { TrainConfig::from_toml(nn::Toml::parse("[model]\ndec_kernel = 28\n", "t.toml")); })
            .find("t.toml:2: key 'model.dec_kernel' must be in [1, 59]; odd, got 28") != std::string::npos);
  // A config built in code is held to the same table.
  TrainConfig c;
  c.model.net.dim = 30;
  CHECK(error_of([&] { c.validate(); }).find("config: key 'model.dim' must be in [1, 65536]; a multiple of model.heads, got 30") !=
        std::string::npos);
  c = TrainConfig{};
  c.optim.schedule.gamma = std::nan("");
  CHECK(error_of([&] { c.validate(); }).find("config: key 'optim.gamma' must be finite, got nan") != std::string::npos);
}

TEST_CASE("config: command-line overrides are read and checked like the file's keys", "[config]") {
  auto with = [](const std::string& set) {
    nn::Toml t = nn::Toml::parse("[train]\nsteps = 5\n", "x.toml");
    t.set_from_string(set);
    return TrainConfig::from_toml(t);
  };
  CHECK(with("train.steps=12").train.steps == 12);
  CHECK(with("model.blend=\"weights\"").model.net.blend == model::BlendForm::Weights);
  CHECK(error_of([&] { with("train.steps=\"ten\""); })
            .find("command-line override: key 'train.steps' must be an integer, got string") != std::string::npos);
  CHECK(error_of([&] { with("train.batch=0"); }).find("command-line override: key 'train.batch' must be positive, got 0") !=
        std::string::npos);
  CHECK(error_of([&] { with("train.stpes=1"); }).find("unknown key 'train.stpes' (command-line override)") !=
        std::string::npos);
}

// model.frames could take one value only (the data layer's 29-frame window): it is no
// longer a key, but configs and checkpoints written with it still load.
TEST_CASE("config: model.frames is the window: read from older files, never written, any other value refused", "[config]") {
  CHECK(TrainConfig::from_toml(nn::Toml::parse("[model]\nframes = 29\n", "old.toml")).model.net.frames == data::kWindow);
  const std::string e = error_of([] { TrainConfig::from_toml(nn::Toml::parse("[model]\nframes = 30\n", "old.toml")); });
  CHECK(e.find("old.toml:2: key 'model.frames' must be 29, got 30") != std::string::npos);
  CHECK(e.find("no longer written") != std::string::npos);
  CHECK(error_of([] { TrainConfig::from_toml(nn::Toml::parse("[model]\nframes = \"29\"\n", "old.toml")); })
            .find("old.toml:2: key 'model.frames' must be an integer") != std::string::npos);
  CHECK(TrainConfig{}.to_toml().find("\nframes =") == std::string::npos);
  TrainConfig c;
  c.model.net.frames = 5;
  CHECK(error_of([&] { c.validate(); }).find("config: key 'model.frames' must be 29, got 5") != std::string::npos);
  // The shipped checkpoints store `frames = 29` and load.
  const model::LoadedFModel f = model::load_fmodel(std::string(DIVA_SOURCE_DIR) + "/models/divatrack.h5");
  CHECK(f.config.name == "shipped");
  CHECK(f.config.net.frames == data::kWindow);
  CHECK(f.model->options.frames == data::kWindow);
  const model::LoadedCalib k = model::load_calib(std::string(DIVA_SOURCE_DIR) + "/models/calib.h5");
  CHECK(k.config.name == "shipped");
  // And so does their stored config written again, without the key.
  const std::string stored = TrainConfig::from_checkpoint(std::string(DIVA_SOURCE_DIR) + "/models/divatrack.h5").to_toml();
  CHECK(TrainConfig::from_toml(nn::Toml::parse(stored, "rewritten")).to_toml() == stored);
}
