#pragma once
// What the trainer's tests share: a fresh scratch folder and configs/ci.toml pointed at it.
#include <filesystem>
#include <string>

#include "nn/gemm.h"
#include "nn/toml.h"
#include "train/config.h"
#include "train/trainer.h"

namespace diva::test {

// A fresh, empty folder <tmp>/diva_train_tests/<name>.
inline std::string tmp_dir(const std::string& name) {
  const std::filesystem::path p = std::filesystem::temp_directory_path() / "diva_train_tests" / name;
  std::filesystem::remove_all(p);
  std::filesystem::create_directories(p);
  return p.string();
}

// configs/ci.toml writing its run and its generated data under `dir`, on one thread (the
// process's count too, as train_fmodel sets it, so parts used alone run as they do there).
inline train::TrainConfig ci_config(const std::string& dir) {
  nn::Toml t = nn::Toml::load(std::string(DIVA_SOURCE_DIR) + "/configs/ci.toml");
  t.set_from_string("train.out_dir=\"" + dir + "/run\"");
  t.set_from_string("data.gen_dir=\"" + dir + "/data\"");
  t.set_from_string("train.threads=1");
  nn::set_num_threads(1);
  return train::TrainConfig::from_toml(t);
}

// Trainer options that print nothing (no log lines, no progress line).
inline train::TrainerOptions quiet() {
  train::TrainerOptions o;
  o.log = [](const std::string&) {};
  o.progress = false;
  return o;
}

}  // namespace diva::test
