// divaeval: the online protocol over held-out clips, printed like the paper's tables and
// written as JSON, CSV and an HTML report. Parsing and printing only.
#include <CLI/CLI.hpp>
#include <unistd.h>

#include <cstdio>
#include <filesystem>

#include <cmath>

#include "data/resample.h"
#include "data/windows.h"
#include "model/model_file.h"
#include "nn/error.h"
#include "nn/gemm.h"
#include "train/html_report.h"
#include "train/report.h"
#include "train/trainer.h"

int main(int argc, char** argv) {
  CLI::App app{"divaeval: evaluate a trained DivaTrack model with the paper's metrics (online protocol)"};
  std::string ckpt, data, split = "test", calib, json, csv;
  int64_t max_frames = -1;
  int threads = 0;
  bool sample_z = false, no_contacts = false;
  uint64_t seed = 1;
  app.add_option("checkpoint", ckpt, "F-Model checkpoint (e.g. runs/quick/best.h5)")->required()->check(CLI::ExistingFile);
  app.add_option("--data", data, "dataset folder (default: the one the checkpoint's config names)");
  app.add_option("--split", split, "split to evaluate: test, val or train")->check(CLI::IsMember({"test", "val", "train"}));
  app.add_option("--calib", calib, "calibration-model checkpoint: also report DivaTrack* (predicted skeletons)")
      ->check(CLI::ExistingFile);
  app.add_option("--json", json, "write the report as JSON");
  app.add_option("--csv", csv, "write the report as CSV");
  std::string html, logs;
  int html_clip = 0;
  app.add_option("--html", html,
                 "write a self-contained HTML report: metrics, training curves, error bars, a clip's contact timeline "
                 "and 3D viewer");
  app.add_option("--html-clip", html_clip, "which clip of the split the HTML report's viewer shows (index, default 0)")
      ->check(CLI::NonNegativeNumber);
  app.add_option("--logs", logs, "training logs for the HTML report (train_log.csv, val_log.csv; default: the "
                                 "checkpoint's folder)");
  app.add_option("--max-frames", max_frames, "predicted frames per clip (default: all)");
  app.add_flag("--sample-z", sample_z, "z ~ N(0, I) (seeded) instead of z = 0");
  app.add_option("--seed", seed, "seed for --sample-z");
  app.add_flag("--no-contacts", no_contacts, "feed zero contacts to the L-Model (Table 6 ablation)");
  bool no_feedback = false, oracle_contacts = false;
  app.add_flag("--oracle-contacts", oracle_contacts,
               "condition the L-Model on ground-truth contacts instead of predicted ones (Table 6 upper bound)");
  app.add_flag("--no-feedback", no_feedback, "never feed the predicted lower body back (zero history)");
  bool oracle_history = false;
  app.add_flag("--oracle-history", oracle_history,
               "condition the L-Model on the ground-truth previous lower body (teacher forcing; the feedback's upper bound)")
      ->excludes("--no-feedback");
  bool resample = false;
  std::string perturb;
  app.add_option("--perturb", perturb,
                 "perturb the tracker input, e.g. pos_noise=0.002,imu_bias=0.2 (keys as the config's [augment]; one draw "
                 "per clip)");
  app.add_flag("--resample", resample,
               "resample clips at another frame rate to the model's (otherwise they are refused)");
  app.add_option("--threads", threads, "threads")->check(CLI::NonNegativeNumber);
  CLI11_PARSE(app, argc, argv);
  try {
    diva::nn::set_num_threads(threads);
    diva::model::LoadedFModel lm = diva::model::load_fmodel(ckpt);
    diva::train::DataConfig dc = diva::train::TrainConfig::from_checkpoint(ckpt).data;
    if (!data.empty()) dc.dir = data;
    const std::string dir = diva::train::ensure_dataset(dc, [](const std::string& s) { std::fprintf(stderr, "%s\n", s.c_str()); });
    std::vector<diva::data::Clip> clips = diva::data::load_split(dir, split);
    if (!lm.fps_recorded)
      std::fprintf(stderr, "note: %s does not record its training frame rate (written before it was stored): taken as "
                   "60 Hz\n", ckpt.c_str());
    for (auto& c : clips)
      if (resample && std::abs(c.fps - lm.fps) > 1e-6 * lm.fps) {
        std::fprintf(stderr, "note: clip %s resampled %g Hz -> %g Hz (the model's rate)\n", c.name.c_str(), c.fps, lm.fps);
        c = diva::data::resample_clip(c, lm.fps);
      }
    std::vector<const diva::data::Clip*> ptrs;
    for (const auto& c : clips) ptrs.push_back(&c);
    diva::train::EvalRequest req;
    req.max_frames = max_frames;
    req.sample_z = sample_z;
    req.seed = seed;
    // A model trained without contacts is evaluated without them (as in training and the runtime).
    req.use_contacts = lm.config.use_contacts && !no_contacts;
    req.feedback = !no_feedback;
    req.oracle_contacts = oracle_contacts;
    req.oracle_history = oracle_history;
    req.features = lm.config.features;
    req.model_fps = lm.fps;
    req.body_convention = lm.body_convention;
    req.perturb = diva::data::parse_perturbation(perturb);
    req.perturb_seed = seed;
    if (req.perturb.any()) std::fprintf(stderr, "note: tracker input perturbed: %s\n", req.perturb.describe().c_str());
    if (oracle_contacts && !req.use_contacts)
      throw diva::Error("--oracle-contacts needs a model that reads contacts; " + ckpt +
                        (no_contacts ? " is evaluated with --no-contacts" : " was trained with cvae.use_contacts = false"));
    if (lm.model->is_baseline() && (oracle_contacts || no_contacts || oracle_history || no_feedback))
      throw diva::Error("--oracle-contacts, --no-contacts, --oracle-history and --no-feedback need a DivaTrack model; " + ckpt +
                        " is a baseline (model.arch = " + diva::model::arch_name(lm.model->options.arch) +
                        "), which has no L-Model");
    req.mean_pose = lm.mean_pose;
    diva::model::LoadedCalib lc;
    if (!calib.empty()) {
      lc = diva::model::load_calib(calib);
      req.calib = lc.model.get();
    }
    const bool tty = isatty(STDERR_FILENO);
    req.progress = [&](const std::string& stage, int done, int total) {
      const int w = 30, fill = total ? done * w / total : w;
      std::fprintf(stderr, "%s[%s%s] %d/%d clips (%s)%s", tty ? "\r" : "", std::string(size_t(fill), '#').c_str(),
                   std::string(size_t(w - fill), '.').c_str(), done, total, stage.c_str(), tty ? "" : "\n");
      if (tty && done == total) std::fprintf(stderr, "\n");
    };
    if (!html.empty()) {
      if (html_clip >= int(ptrs.size()))
        throw diva::Error("--html-clip " + std::to_string(html_clip) + ": the " + split + " split has " +
                          std::to_string(ptrs.size()) + " clips");
      req.trace_clip = html_clip;
    }
    diva::train::EvalReport r = diva::train::evaluate_clips(*lm.model, ptrs, req);
    r.checkpoint = ckpt;
    r.data_dir = dir;
    r.split = split;
    std::printf("%s", diva::train::format_report(r).c_str());
    if (!json.empty()) diva::train::write_report_json(json, r), std::printf("wrote %s\n", json.c_str());
    if (!csv.empty()) diva::train::write_report_csv(csv, r), std::printf("wrote %s\n", csv.c_str());
    if (!html.empty()) {
      diva::train::HtmlReportInput in;
      in.title = "DivaTrack evaluation: " + ckpt;
      in.facts = {{"checkpoint", ckpt},
                  {"config", lm.config.name + ", step " + std::to_string(lm.step)},
                  {"data", dir + " (" + split + " split)"}};
      in.eval = &r;
      std::string log_dir = logs.empty() ? std::filesystem::path(ckpt).parent_path().string() : logs;
      in.log = diva::train::read_training_log(log_dir.empty() ? "." : log_dir);
      diva::train::write_html_report(html, in);
      std::printf("wrote %s\n", html.c_str());
    }
  } catch (const diva::Error& e) {
    std::fprintf(stderr, "divaeval: error: %s\n", e.what());
    return 1;
  }
  return 0;
}
