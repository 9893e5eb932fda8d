// The model's part of a config (model/model_config.h) and the loaders that read it from a
// checkpoint (model/model_file.h): the model's keys are read strictly, the trainer's not at
// all, so a checkpoint loads without the trainer.
#include <catch2/catch.hpp>

#include <filesystem>
#include <string>

#include "model/model_config.h"
#include "model/model_file.h"
#include "nn/checkpoint.h"
#include "support/helpers.h"

using namespace diva;
using namespace diva::model;
using Catch::Contains;
using diva::test::error_of;

namespace {
ModelConfig parse(const std::string& text) { return ModelConfig::from_toml(nn::Toml::parse(text, "m.toml")); }
}  // namespace

TEST_CASE("model config: the model's keys are read, the trainer's left unread", "[model_config]") {
  const nn::Toml t = nn::Toml::parse(R"(name = "tiny"
[model]
dim = 16
heads = 2
blend = "weights"
[cvae]
use_contacts = false
prev_dropout = "the trainer's key: not read here"
[data]
accel = "finite_diff"
traj_fallback = false
gen_hours = "not read either"
[calib]
hidden = 12
steps = 3
[train]
steps = 5
)", "m.toml");
  const ModelConfig c = ModelConfig::from_toml(t);
  CHECK(c.name == "tiny");
  CHECK(c.net.dim == 16);
  CHECK(c.net.heads == 2);
  CHECK(c.net.blend == BlendForm::Weights);
  CHECK(c.net.layers == NetOptions{}.layers);  // absent: the default
  CHECK(!c.use_contacts);
  CHECK(c.features.accel == AccelSource::FiniteDiff);
  CHECK(!c.features.traj_fallback);
  CHECK(c.calib_hidden == 12);
  // The trainer's keys were never read: the trainer's own reader still sees them all.
  const std::string unread = error_of([&] { t.check_all_used(); });
  for (const char* k : {"cvae.prev_dropout", "data.gen_hours", "calib.steps", "train.steps"})
    CHECK_THAT(unread, Contains(k));
  CHECK_THAT(unread, !Contains("model.dim") && !Contains("data.accel") && !Contains("calib.hidden"));
  // Every default is ModelConfig's own.
  const ModelConfig d = parse("");
  const ModelConfig def;
  for (const nn::ConfigKey<ModelConfig>& k : model_config_keys()) CHECK(k.write(d) == k.write(def));
}

TEST_CASE("model config: a wrong type, value or rule names the file, the line, the key and what it must be",
          "[model_config]") {
  CHECK_THAT(error_of([] { parse("[model]\ndim = \"wide\"\n"); }),
             Contains("m.toml:2: key 'model.dim' must be an integer, got string"));
  CHECK_THAT(error_of([] { parse("[model]\nlayers = 0\n"); }),
             Contains("m.toml:2: key 'model.layers' must be in [1, 1024], got 0"));
  CHECK_THAT(error_of([] { parse("[model]\ndim = 10\nheads = 4\n"); }),
             Contains("m.toml:2: key 'model.dim' must be in [1, 65536]; a multiple of model.heads, got 10"));
  CHECK_THAT(error_of([] { parse("\n[data]\naccel = \"gyro\"\n"); }),
             Contains("m.toml:3: key 'data.accel' must be \"imu\", \"finite_diff\" or \"none\", got \"gyro\""));
  CHECK_THAT(error_of([] { parse("[cvae]\nuse_contacts = 1\n"); }), Contains("m.toml:2: key 'cvae.use_contacts'"));
  CHECK_THAT(error_of([] { parse("[calib]\nhidden = -3\n"); }), Contains("key 'calib.hidden' must be in [1, 2^20], got -3"));
  CHECK_THAT(error_of([] { parse("[model]\narch = \"regress\"\nstreams = \"proj\"\n"); }),
             Contains("key 'model.streams' must be \"both\", \"proj\" or \"traj\"; \"both\" unless model.arch is "
                      "\"divatrack\", got \"proj\""));
  // The legacy keys too: model.frames may only say 29; model.blend_residual sets blend.
  CHECK_THAT(error_of([] { parse("[model]\nframes = 5\n"); }), Contains("m.toml:2: key 'model.frames' must be 29"));
  CHECK(parse("[model]\nframes = 29\n").net.frames == 29);
  CHECK(parse("[model]\nblend_residual = true\n").net.blend == BlendForm::Residual);
}

TEST_CASE("model file: load_fmodel builds the model the stored config's model keys describe, and no more",
          "[model_config]") {
  namespace fs = std::filesystem;
  const fs::path dir = fs::temp_directory_path() / "diva_model_config_test";
  fs::create_directories(dir);
  NetOptions o;
  o.dim = 8, o.heads = 2, o.layers = 1, o.ff = 8, o.latent = 4, o.dec_hidden = 4, o.dec_kernel = 5;
  nn::Rng rng(3);
  FModel m(o, rng);
  auto save = [&](const std::string& name, const std::string& config) {
    const std::string path = (dir / name).string();
    nn::CheckpointInfo info;
    info.config = config;
    info.step = 7;
    nn::save_checkpoint(path, m, nullptr, info, [](h5::File& f) { write_training_meta(f, 50); });
    return path;
  };
  const std::string net = "[model]\ndim = 8\nheads = 2\nlayers = 1\nff = 8\nlatent = 4\ndec_hidden = 4\ndec_kernel = 5\n";
  // A trainer's key this build does not know (a newer trainer's) does not stop the model
  // from loading: the loader reads the model's keys only.
  const std::string ok = save("ok.h5", "name = \"tiny\"\n" + net +
                                           "[cvae]\nuse_contacts = false\n[data]\naccel = \"none\"\n"
                                           "[train]\na_newer_trainer_key = 1\n");
  const LoadedFModel lm = load_fmodel(ok);
  CHECK(lm.config.name == "tiny");
  CHECK(!lm.config.use_contacts);
  CHECK(lm.config.features.accel == AccelSource::None);
  CHECK(lm.model->options.dim == 8);
  CHECK(lm.step == 7);
  CHECK(lm.fps == 50);
  const nn::NamedTensors want = m.state(), got = lm.model->state();
  REQUIRE(got.size() == want.size());
  for (size_t j = 0; j < want.size(); ++j) {
    INFO(want[j].first);
    REQUIRE(got[j].first == want[j].first);
    REQUIRE(got[j].second.numel() == want[j].second.numel());
    for (int64_t i = 0; i < want[j].second.numel(); ++i) REQUIRE(got[j].second.get(i) == want[j].second.get(i));
  }
  // A wrong model value names the checkpoint, the key and what it must be.
  const std::string bad = save("bad.h5", net + "[data]\naccel = \"gyro\"\n");
  CHECK_THAT(error_of([&] { load_fmodel(bad); }),
             Contains(bad + " (stored config):10: key 'data.accel' must be \"imu\", \"finite_diff\" or \"none\", got "
                            "\"gyro\""));
  const std::string wrong_type = save("type.h5", net + "[cvae]\nuse_contacts = 1\n");
  CHECK_THAT(error_of([&] { load_fmodel(wrong_type); }),
             Contains(wrong_type + " (stored config):10: key 'cvae.use_contacts'"));
  // A stored config that describes another model than the weights holds: refused.
  std::string wider = net;
  wider.replace(wider.find("dim = 8"), 7, "dim = 12");
  CHECK_THROWS_AS(load_fmodel(save("wider.h5", wider)), Error);
  fs::remove_all(dir);
}
