// divatrack: live-style DivaTrack inference with the weights compiled into this binary (or
// a checkpoint given on the command line). Tracker frames come from a CSV file, a clip, or
// a stream on stdin; poses go out as CSV, and the motion as BVH and as a clip. Parsing
// and printing only: the work is diva::Tracker and runtime/motion_io.h.
#include <CLI/CLI.hpp>

#include <cmath>
#include <cstdio>
#include <fstream>
#include <iostream>
#include <memory>
#include <string>

#include "data/clip.h"
#include "nn/error.h"
#include "runtime/motion_io.h"
#include "runtime/tracker.h"

namespace {

bool ends_with(const std::string& s, const std::string& e) {
  return s.size() >= e.size() && s.compare(s.size() - e.size(), e.size(), e) == 0;
}

diva::CalibrationPoses calibration_of(const diva::data::Clip& c) {
  diva::CalibrationPoses p;
  const int J = diva::model::kNumSegments;
  for (int i = 0; i < diva::data::kNumCalibrationPoses; ++i)
    for (int k = 0; k < 3; ++k) {
      const int seg = diva::model::kTrackerSegments[size_t(k)];
      for (int d = 0; d < 3; ++d) p.pose[i][k].position[d] = c.calib_positions[size_t((i * J + seg) * 3 + d)];
      for (int d = 0; d < 4; ++d) p.pose[i][k].rotation[d] = c.calib_orientations[size_t((i * J + seg) * 4 + d)];
    }
  return p;
}

}  // namespace

int main(int argc, char** argv) {
  CLI::App app{"divatrack: full-body poses from head and hand trackers (DivaTrack, live-style inference)"};
  std::string input, csv_out, bvh_out, clip_out, checkpoint, calib, skeleton = "auto";
  diva::TrackerOptions opt;
  bool header = false;
  app.add_option("input", input,
                 "tracker frames: a CSV file (columns: divatrack --csv-header), a clip (.h5), or - for a CSV stream "
                 "on stdin (one pose line out per frame in)");
  app.add_option("--csv", csv_out, "write poses as CSV (- for stdout; the default for a stream)");
  app.add_option("--bvh", bvh_out, "write the predicted motion as BVH (Xsens naming, cm, Y up)");
  app.add_option("--clip", clip_out, "write the predicted motion as a clip (.h5) that divaeval and divadata read");
  app.add_option("--checkpoint", checkpoint, "use this F-Model checkpoint instead of the embedded weights")
      ->check(CLI::ExistingFile);
  app.add_option("--calib", calib, "calibration-model checkpoint: skeleton from a clip's six calibration poses")
      ->check(CLI::ExistingFile);
  app.add_option("--skeleton", skeleton,
                 "auto (the clip's own for a clip input, else the default), clip, or default (173.77 cm average)")
      ->check(CLI::IsMember({"auto", "clip", "default"}));
  app.add_flag("--sample-z", opt.sample_z, "z ~ N(0, I) (seeded) instead of z = 0");
  app.add_option("--seed", opt.seed, "seed for --sample-z");
  app.add_option("--threads", opt.threads, "1: serial, 2: the two P-Models in parallel, 0: OpenMP's default")
      ->check(CLI::NonNegativeNumber);
  app.add_flag("--resample", opt.resample,
               "resample input at another frame rate onto the model's clock (otherwise such input is refused)");
  app.add_option("--max-gap", opt.max_gap, "seconds: a longer gap in the input restarts the history");
  std::string windows_out;
  app.add_option("--windows", windows_out,
                 "write the network's inputs and outputs of every tick into this folder (checks an ONNX export of the "
                 "same checkpoint: tools/web/onnx_run.mjs)");
  app.add_flag("--csv-header", header, "print the tracker CSV header and exit");
  CLI11_PARSE(app, argc, argv);
  if (header) {
    std::printf("%s\n", diva::runtime::tracker_csv_header().c_str());
    return 0;
  }
  if (input.empty()) {
    std::fprintf(stderr, "divatrack: no input (a tracker CSV, a clip .h5, or - for stdin); see --help\n");
    return 2;
  }
  try {
    const bool stream = input == "-";
    if (stream && csv_out.empty()) csv_out = "-";
    if (csv_out.empty() && bvh_out.empty() && clip_out.empty() && windows_out.empty())
      throw diva::Error("nothing to write: give --csv, --bvh, --clip or --windows");
    if (!windows_out.empty() && opt.sample_z)
      throw diva::Error("--windows: the ONNX export computes z = 0; drop --sample-z");
    opt.keep_window = !windows_out.empty();
    const bool to_stdout = csv_out == "-";
    FILE* log = to_stdout ? stderr : stdout;

    diva::Tracker tracker = [&] {
      if (!checkpoint.empty()) return diva::Tracker::from_file(checkpoint, opt);
      const diva::EmbeddedWeights w = diva::embedded_weights();
      return diva::Tracker::from_memory(w.data, w.size, opt, std::string("embedded ") + w.name);
    }();
    const diva::TrackerInfo info = tracker.info();
    std::fprintf(log,
                 "divatrack: model %s (%s config, d=%lld, %lld layers, %lld parameters, %lld training steps, %g Hz)\n",
                 info.source.c_str(), info.config_name.c_str(), static_cast<long long>(info.dim),
                 static_cast<long long>(info.layers), static_cast<long long>(info.parameters),
                 static_cast<long long>(info.step), info.fps);
    std::fprintf(log, "divatrack: kernels %s\n", info.kernels.c_str());
    if (info.untrained())
      std::fprintf(log,
                   "divatrack: WARNING: this model is UNTRAINED (random weights): the poses are not meaningful. Build "
                   "with -DDIVA_EMBED_CHECKPOINT=runs/quick/best.h5 (or pass --checkpoint) for a trained one.\n");

    std::vector<diva::TrackerFrame> frames;
    std::unique_ptr<diva::data::Clip> clip;
    if (!stream && ends_with(input, ".h5")) {
      clip = std::make_unique<diva::data::Clip>(diva::data::read_clip(input));
      if (std::abs(clip->fps - info.fps) > 1e-6 * info.fps && !opt.resample)
        throw diva::Error(input + " is at " + std::to_string(clip->fps) + " Hz, the model runs at " +
                          std::to_string(info.fps) + " Hz: pass --resample, or convert it with divadata convert --fps");
      frames = diva::runtime::frames_from_clip(*clip);
      std::fprintf(log, "divatrack: clip %s, %lld frames at %g Hz\n", input.c_str(), static_cast<long long>(clip->frames),
                   clip->fps);
    }
    // Skeleton.
    if (!calib.empty()) {
      if (!clip || !clip->has_calibration())
        throw diva::Error("--calib needs a clip input with the six calibration poses");
      tracker.calibrate(calibration_of(*clip), calib);
      std::fprintf(log, "divatrack: skeleton from the calibration model (%s)\n", calib.c_str());
    } else if ((skeleton == "auto" && clip) || skeleton == "clip") {
      if (!clip) throw diva::Error("--skeleton clip needs a clip input");
      double o[diva::kTrackerJoints][3];
      for (int j = 0; j < diva::kTrackerJoints; ++j)
        for (int k = 0; k < 3; ++k) o[j][k] = clip->offsets(j, k);
      tracker.set_skeleton(o);
      std::fprintf(log, "divatrack: skeleton of the clip (ground truth)\n");
    } else {
      std::fprintf(log, "divatrack: default skeleton (173.77 cm average subject)\n");
    }

    std::ofstream csv_file;
    std::ostream* csv = nullptr;
    if (to_stdout) {
      csv = &std::cout;
    } else if (!csv_out.empty()) {
      csv_file.open(csv_out);
      if (!csv_file) throw diva::Error(csv_out + ": cannot write");
      csv = &csv_file;
    }
    if (csv) *csv << diva::runtime::pose_csv_header() << "\n";

    diva::runtime::PoseSequence seq;
    seq.fps = info.fps;
    double s[diva::kTrackerJoints][3];
    tracker.skeleton(s);
    for (int j = 0; j < diva::kTrackerJoints; ++j)
      for (int k = 0; k < 3; ++k) seq.skeleton(j, k) = s[j][k];
    int64_t n_frames = 0, flagged = 0, refused = 0;
    std::vector<diva::NetworkWindow> windows;
    auto run = [&](const diva::TrackerFrame& f) {
      const diva::TrackerPose& p = tracker.push(f);
      if (opt.keep_window && p.ticks > 0 && tracker.last_window() && tracker.last_window()->time == p.time)
        windows.push_back(*tracker.last_window());
      ++n_frames;
      if ((p.status & diva::kRateMismatch) && refused++ == 0)
        std::fprintf(stderr, "divatrack: the input's frame rate is not the model's %g Hz: frames are refused (pass "
                     "--resample to resample them)\n", info.fps);
      if (p.status & ~uint32_t(diva::kWarmingUp)) ++flagged;
      if (csv) {
        *csv << diva::runtime::format_pose_csv(p) << "\n";
        if (stream) csv->flush();
      }
      // A push that advanced several ticks (slow or gappy input) stands for each of them.
      for (int i = 0; i < p.ticks; ++i) seq.poses.push_back(p);
    };
    if (clip) {
      for (const auto& f : frames) run(f);
    } else {
      std::ifstream file;
      std::istream* in = &std::cin;
      if (!stream) {
        file.open(input);
        if (!file) throw diva::Error(input + ": cannot read");
        in = &file;
      }
      std::string line, err;
      int64_t lineno = 0;
      diva::TrackerFrame f;
      while (std::getline(*in, line)) {
        ++lineno;
        if (diva::runtime::parse_tracker_csv(line, f, &err)) {
          run(f);
        } else if (!err.empty() && err != "empty line") {
          // One bad line in a live stream should not end the session; in a file it is an error.
          if (!stream) throw diva::Error(input + ": line " + std::to_string(lineno) + ": " + err);
          std::fprintf(stderr, "divatrack: stdin line %lld skipped: %s\n", static_cast<long long>(lineno), err.c_str());
        }
      }
    }
    if (csv) csv->flush();
    std::fprintf(log, "divatrack: %lld frames in, %zu model frames out, %lld flagged (held, repeated or restarted)%s\n",
                 static_cast<long long>(n_frames), seq.poses.size(), static_cast<long long>(flagged),
                 refused ? (", " + std::to_string(refused) + " refused for their frame rate").c_str() : "");
    if (!bvh_out.empty() && !seq.poses.empty()) {
      diva::runtime::write_bvh(bvh_out, seq);
      std::fprintf(log, "divatrack: wrote %s (%zu frames)\n", bvh_out.c_str(), seq.poses.size());
    }
    if (!windows_out.empty()) {
      diva::runtime::write_network_windows(windows_out, windows);
      std::fprintf(log, "divatrack: wrote %zu network windows to %s\n", windows.size(), windows_out.c_str());
    }
    if (!clip_out.empty() && !seq.poses.empty()) {
      diva::data::write_clip(clip_out, diva::runtime::clip_from_poses(seq, "divatrack"));
      std::fprintf(log, "divatrack: wrote %s\n", clip_out.c_str());
    }
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "divatrack: %s\n", e.what());
    return 1;
  }
}
