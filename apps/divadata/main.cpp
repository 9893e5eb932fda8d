// divadata: generate, convert and inspect clips. Thin: parsing and printing only; every
// action is a library call in src/data.
#include <CLI/CLI.hpp>

#include <cstdio>
#include <filesystem>
#include <iostream>

#include "data/import.h"
#include "data/quality.h"
#include "data/synth.h"
#include "nn/error.h"

using namespace diva::data;

int main(int argc, char** argv) {
  CLI::App app{"divadata: DivaTrack clip tools (synthetic generator, MVNX/BVH import, inspection)"};
  app.require_subcommand(1);

  GenOptions gen;
  std::string gen_out;
  auto* g = app.add_subcommand("gen", "generate a synthetic Xsens-style dataset (clips + manifest.tsv)");
  g->add_option("--out,-o", gen_out, "output directory")->required();
  g->add_option("--seed", gen.seed, "random seed (output is deterministic for a seed)");
  g->add_option("--hours", gen.hours, "total motion to generate, hours")->check(CLI::PositiveNumber);
  g->add_option("--subjects", gen.subjects, "number of subjects")->check(CLI::PositiveNumber);
  g->add_option("--test-subjects", gen.test_subjects, "subjects held out for test");
  g->add_option("--val-subjects", gen.val_subjects, "subjects held out for validation");
  g->add_option("--clip-seconds", gen.clip_seconds, "length of each clip, s")->check(CLI::PositiveNumber);
  g->add_option("--fps", gen.clip.fps, "frame rate, Hz")->check(CLI::PositiveNumber);
  g->add_option("--acc-noise", gen.clip.acc_noise, "accelerometer noise, m/s^2");

  std::string conv_in, conv_out;
  ImportOptions imp;
  auto* c = app.add_subcommand("convert", "convert an Xsens MVNX (v3/v4) or BVH file to a clip");
  c->add_option("input", conv_in, "input .mvnx or .bvh")->required();
  c->add_option("output", conv_out, "output clip .h5")->required();
  c->add_flag("--allow-partial", imp.allow_partial, "accept UpperBody/LowerBody MVN configurations");
  c->add_option("--fps", imp.target_fps, "decimate to this rate (an integer divisor of the file's)");
  c->add_option("--subject", imp.subject_id, "subject id");
  c->add_option("--height", imp.subject_height, "subject height, m");
  c->add_option("--category", imp.category, "motion category of the clip");

  std::string man_dir;
  std::vector<std::string> man_test, man_val;
  auto* m = app.add_subcommand("manifest", "index a folder of clips (e.g. converted recordings) as a dataset");
  m->add_option("dir", man_dir, "folder of .h5 clips; manifest.tsv is written there")->required();
  m->add_option("--test", man_test, "subject ids held out for test")->delimiter(',');
  m->add_option("--val", man_val, "subject ids held out for validation")->delimiter(',');
  std::string insp;
  bool quality = false;
  auto* i = app.add_subcommand("inspect", "summarise a clip (.h5) or a dataset directory (manifest.tsv)");
  i->add_option("path", insp, "clip file or dataset directory")->required();
  i->add_flag("--quality", quality, "also print the generator quality checks per clip");

  CLI11_PARSE(app, argc, argv);
  try {
    if (*g) {
      const GenSummary s = generate_dataset(gen_out, gen);
      std::printf("wrote %zu clips, %.1f min of motion, to %s in %.1f s (%.0f x real time)\n", s.clips.size(),
                  s.seconds_of_motion / 60.0, gen_out.c_str(), s.wall_seconds,
                  s.seconds_of_motion / std::max(s.wall_seconds, 1e-9));
    } else if (*c) {
      ImportReport rep;
      const Clip clip = import_file(conv_in, imp, &rep);
      for (const auto& n : rep.notes) std::printf("note: %s\n", n.c_str());
      write_clip(conv_out, clip);
      std::printf("wrote %s: %lld frames at %.2f Hz\n", conv_out.c_str(), static_cast<long long>(clip.frames), clip.fps);
    } else if (*m) {
      const auto entries = build_manifest(man_dir, man_test, man_val);
      int n[3] = {0, 0, 0};
      for (const auto& e : entries) ++n[e.split == "train" ? 0 : e.split == "val" ? 1 : 2];
      std::printf("wrote %s/manifest.tsv: %zu clips (%d train, %d val, %d test)\n", man_dir.c_str(), entries.size(), n[0],
                  n[1], n[2]);
    } else if (*i) {
      namespace fs = std::filesystem;
      auto show_quality = [&](const Clip& clip) {
        const ClipQuality q = clip_quality(clip);
        std::printf("  quality: max contact foot speed %.4f m/s, bone error %.2e m, min foot height %.4f m, "
                    "acc vs 2nd diff (low freq) %.3f, strike energy ratio %.2f (%lld strikes)\n",
                    q.max_contact_speed, q.max_bone_error, q.min_foot_height, q.acc_lowfreq_rel_error,
                    q.strike_energy_ratio, static_cast<long long>(q.strikes));
      };
      if (fs::is_directory(insp)) {
        const auto entries = read_manifest((fs::path(insp) / "manifest.tsv").string());
        std::vector<ClipSummary> sums;
        std::vector<std::string> splits;
        for (const auto& e : entries) {
          const Clip clip = read_clip((fs::path(insp) / e.file).string());
          sums.push_back(summarize_clip(clip));
          splits.push_back(e.split);
          if (quality) {
            std::printf("%s\n", e.file.c_str());
            show_quality(clip);
          }
        }
        std::cout << format_dataset_summary(sums, splits);
      } else {
        const Clip clip = read_clip(insp);
        std::cout << format_summary(summarize_clip(clip));
        if (quality) show_quality(clip);
      }
    }
  } catch (const diva::Error& e) {
    std::fprintf(stderr, "divadata: error: %s\n", e.what());
    return 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "divadata: error: %s\n", e.what());
    return 1;
  }
  return 0;
}
