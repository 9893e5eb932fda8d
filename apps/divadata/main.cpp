// divadata: generate, convert and inspect clips. Thin: parsing and printing only; every
// action is a library call in src/data.
#include <CLI/CLI.hpp>

#include <algorithm>
#include <cstdio>
#include <filesystem>
#include <iostream>

#include "data/compare.h"
#include "data/export.h"
#include "data/import.h"
#include "data/gait_quality.h"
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
  c->add_option("--fps", imp.target_fps,
                 "resample to this rate (pelvis linear, orientations slerp, positions by forward kinematics)")
      ->check(CLI::PositiveNumber);
  c->add_option("--subject", imp.subject_id, "subject id");
  c->add_option("--height", imp.subject_height, "subject height, m");
  c->add_option("--category", imp.category, "motion category of the clip");

  std::string exp_in, exp_out;
  MvnxExportOptions exp;
  auto* x = app.add_subcommand("export", "write a clip as an Xsens MVNX (v4, or v3-style segment frames) or BVH file");
  x->add_option("clip", exp_in, "input clip .h5")->required()->check(CLI::ExistingFile);
  x->add_option("output", exp_out, "output .mvnx or .bvh")->required();
  x->add_option("--mvnx-version", exp.version, "MVNX version: 4 (MVN v4 segment frames) or 3 (v3-style arm frames)")
      ->check(CLI::IsMember({3, 4}));
  bool exp_no_acc = false;
  x->add_flag("--no-acceleration", exp_no_acc,
              "leave out sensorFreeAcceleration (a positions-and-orientations export; convert derives it)");

  std::string cmp_a, cmp_b;
  auto* cmp = app.add_subcommand("compare", "distribution distances between two datasets (speeds, accelerations, step "
                                            "frequency, joint angles, contacts)");
  cmp->add_option("A", cmp_a, "a dataset folder (manifest.tsv, or any folder of .h5 clips) or one clip")->required();
  cmp->add_option("B", cmp_b, "the same for the other side")->required();

  std::string mig_in, mig_out;
  auto* mig = app.add_subcommand("migrate", "re-express a clip of an older body convention in MVN v4's (docs/FORMAT.md)");
  mig->add_option("input", mig_in, "clip .h5 of an older body convention")->required()->check(CLI::ExistingFile);
  mig->add_option("output", mig_out, "output clip .h5 (may be the input)")->required();

  std::string man_dir;
  std::vector<std::string> man_test, man_val;
  auto* m = app.add_subcommand("manifest", "index a folder of clips (e.g. converted recordings) as a dataset");
  m->add_option("dir", man_dir, "folder of .h5 clips; manifest.tsv is written there")->required();
  m->add_option("--test", man_test, "subject ids held out for test")->delimiter(',');
  m->add_option("--val", man_val, "subject ids held out for validation")->delimiter(',');
  std::vector<std::string> insp;
  bool quality = false;
  auto* i = app.add_subcommand("inspect", "summarise clips (.h5) or dataset directories (manifest.tsv)");
  i->add_option("path", insp, "clip files or dataset directories")->required();
  i->add_flag("--quality", quality,
              "also print the quality checks per clip and the gait-coherence table over all of them; exits 2 when "
              "a gait check fails");

  CLI11_PARSE(app, argc, argv);
  try {
    if (*g) {
      const GenSummary s = generate_dataset(gen_out, gen);
      std::printf("wrote %zu clips, %.1f min of motion, to %s in %.1f s (%.0f x real time)\n", s.clips.size(),
                  s.seconds_of_motion / 60.0, gen_out.c_str(), s.wall_seconds,
                  s.seconds_of_motion / std::max(s.wall_seconds, 1e-9));
    } else if (*c) {
      ImportReport rep;
      const Clip clip = convert_file(conv_in, conv_out, imp, &rep);
      for (const auto& n : rep.notes) std::printf("note: %s\n", n.c_str());
      std::printf("wrote %s: %lld frames at %.2f Hz\n", conv_out.c_str(), static_cast<long long>(clip.frames), clip.fps);
    } else if (*x) {
      const Clip clip = read_clip(exp_in);
      exp.accelerations = !exp_no_acc;
      export_file(exp_out, clip, exp);
      std::printf("wrote %s: %lld frames at %.2f Hz\n", exp_out.c_str(), static_cast<long long>(clip.frames), clip.fps);
    } else if (*cmp) {
      namespace fs = std::filesystem;
      // A clip, a dataset (every split of its manifest) or a folder of clips.
      auto load = [](const std::string& p) {
        std::vector<std::string> files;
        if (!fs::is_directory(p)) {
          files.push_back(p);
        } else if (fs::exists(fs::path(p) / "manifest.tsv")) {
          for (const auto& e : read_manifest((fs::path(p) / "manifest.tsv").string())) files.push_back((fs::path(p) / e.file).string());
        } else {
          for (const auto& e : fs::directory_iterator(p))
            if (e.path().extension() == ".h5") files.push_back(e.path().string());
          std::sort(files.begin(), files.end());
        }
        if (files.empty()) throw diva::Error(p + ": no clips");
        std::vector<Clip> clips;
        for (const auto& f : files) clips.push_back(read_clip(f));
        return clips;
      };
      const std::vector<Clip> a = load(cmp_a), b = load(cmp_b);
      std::vector<const Clip*> pa, pb;
      for (const auto& c : a) pa.push_back(&c);
      for (const auto& c : b) pb.push_back(&c);
      const DatasetStats sa = dataset_stats(pa), sb = dataset_stats(pb);
      std::cout << format_comparison(compare_datasets(sa, sb), cmp_a, cmp_b, sa, sb);
    } else if (*mig) {
      ReadOptions ro;
      ro.migrate = true;
      const Clip clip = read_clip(mig_in, ro);
      write_clip(mig_out, clip);
      std::printf("wrote %s in body convention %d (MVN v4 segment frames)\n", mig_out.c_str(), diva::model::kBodyConvention);
    } else if (*m) {
      const auto entries = build_manifest(man_dir, man_test, man_val);
      int n[3] = {0, 0, 0};
      for (const auto& e : entries) {
        ++n[e.split == "train" ? 0 : e.split == "val" ? 1 : 2];
        if (e.partial_body)
          std::printf("note: %s is a partial-body recording (imported with --allow-partial): its missing half is not "
                      "ground truth\n", e.file.c_str());
      }
      std::printf("wrote %s/manifest.tsv: %zu clips (%d train, %d val, %d test)%s\n", man_dir.c_str(), entries.size(),
                  n[0], n[1], n[2], n[0] == 0 ? "; no training split: an evaluation-only dataset" : "");
    } else if (*i) {
      namespace fs = std::filesystem;
      auto show_quality = [&](const Clip& clip) {
        const ClipQuality q = clip_quality(clip);
        std::printf("  quality: max contact foot speed %.4f m/s, bone error %.2e m, min foot height %.4f m, "
                    "acc vs 2nd diff (low freq) %.3f, strike energy ratio %.2f (%lld strikes)\n",
                    q.max_contact_speed, q.max_bone_error, q.min_foot_height, q.acc_lowfreq_rel_error,
                    q.strike_energy_ratio, static_cast<long long>(q.strikes));
      };
      std::vector<Clip> all;  // kept for the gait table (only with --quality)
      for (const std::string& path : insp) {
        if (fs::is_directory(path)) {
          const auto entries = read_manifest((fs::path(path) / "manifest.tsv").string());
          std::vector<ClipSummary> sums;
          std::vector<std::string> splits;
          for (const auto& e : entries) {
            Clip clip = read_clip((fs::path(path) / e.file).string());
            sums.push_back(summarize_clip(clip));
            splits.push_back(e.split);
            if (quality) {
              std::printf("%s\n", e.file.c_str());
              show_quality(clip);
              all.push_back(std::move(clip));
            }
          }
          std::cout << format_dataset_summary(sums, splits);
        } else {
          Clip clip = read_clip(path);
          std::cout << format_summary(summarize_clip(clip));
          if (quality) {
            show_quality(clip);
            all.push_back(std::move(clip));
          }
        }
      }
      if (quality) {
        std::vector<const Clip*> ptrs;
        for (const auto& c : all) ptrs.push_back(&c);
        const auto checks = gait_quality(ptrs);
        std::printf("gait coherence over %zu clip(s):\n", all.size());
        std::cout << format_gait_quality(checks);
        if (!gait_quality_passes(checks)) {
          std::fprintf(stderr, "divadata: a gait quality check failed\n");
          return 2;
        }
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
