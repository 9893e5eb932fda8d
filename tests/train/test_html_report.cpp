// The HTML report's C++ side: the traced clip is the online protocol's, the document is
// self-contained and no name in the data can end its script element, the training logs
// are read strictly, long logs are averaged, and the compiled-in bundle is the committed
// one. That a browser draws it is tools/web/test/report_test.mjs (ctest web_report_browser).
#include <catch2/catch.hpp>

#include <filesystem>
#include <fstream>
#include <sstream>

#include "data/synth.h"
#include "support/helpers.h"
#include "train/evaluate.h"
#include "train/html_report.h"
#include "train/report.h"

using namespace diva;
using namespace diva::train;
namespace fs = std::filesystem;

namespace {

std::string slurp(const fs::path& p) {
  std::ifstream f(p, std::ios::binary);
  std::stringstream s;
  s << f.rdbuf();
  return s.str();
}

size_t count(const std::string& s, const std::string& what) {
  size_t n = 0;
  for (size_t at = s.find(what); at != std::string::npos; at = s.find(what, at + 1)) ++n;
  return n;
}

struct Fixture {
  TrainConfig cfg = TrainConfig::from_toml(nn::Toml::load(std::string(DIVA_SOURCE_DIR) + "/configs/ci.toml"));
  nn::Rng rng{4};
  model::FModel net{cfg.model.net, rng};
  std::vector<data::Clip> clips;
  Fixture() {
    net.eval();
    nn::Rng srng(2);
    data::GenClipOptions go;
    go.seconds = 2.5;
    clips.push_back(data::generate_clip(data::sample_subject("a", srng), {data::Category::Walk}, 1, go, "a"));
    clips.push_back(data::generate_clip(data::sample_subject("b", srng), {data::Category::Squat}, 2, go, "b"));
  }
  std::vector<const data::Clip*> ptrs() const { return {&clips[0], &clips[1]}; }
};

}  // namespace

TEST_CASE("html report: the traced clip is what the online protocol predicted for it", "[report]") {
  Fixture fx;
  EvalRequest req;
  req.trace_clip = 1;
  req.trace_frames = 100;
  req.max_frames = 50;
  const EvalReport r = evaluate_clips(fx.net, fx.ptrs(), req);
  const ClipTrace& t = r.trace;
  const data::Clip& c = fx.clips[1];
  REQUIRE(t.defined());
  CHECK(t.name == c.name);
  CHECK(t.first_predicted == 29);
  CHECK(t.frames == 29 + 50);  // max_frames predicted frames after the first window's start-up
  const int J = model::kNumSegments;
  // Predictions: exactly the frames the protocol predicted, equal to its on_frame poses.
  OnlineOptions oo;
  oo.max_frames = 50;
  std::vector<model::Pose> seen(size_t(c.frames));
  oo.on_frame = [&](int clip, int64_t f, const model::Pose& p, const float*) {
    if (clip == 1) seen[size_t(f)] = p;
  };
  evaluate_online(fx.net, fx.ptrs(), oo);
  for (int64_t f = 0; f < t.frames; ++f) {
    const bool predicted = f >= t.first_predicted;
    CHECK(std::isnan(t.pred[size_t(f * J * 3)]) == !predicted);
    CHECK(std::isnan(t.pred_contact[size_t(f * 2)]) == !predicted);
    for (int j = 0; j < J; ++j)
      for (int k = 0; k < 3; ++k) {
        CHECK(t.gt[size_t((f * J + j) * 3 + k)] == float(c.positions[size_t((f * J + j) * 3 + k)]));
        if (predicted) CHECK(t.pred[size_t((f * J + j) * 3 + k)] == float(seen[size_t(f)].pos[size_t(j)][k]));
      }
    CHECK(t.gt_contact[size_t(f * 2 + 1)] == float(c.contacts[size_t(f * 2 + 1)]));
    // Trackers: head, left hand, right hand poses of the clip.
    CHECK(t.trackers[size_t((f * 3 + 2) * 7)] == float(c.pos(f, model::RightHand)[0]));
    CHECK(t.trackers[size_t((f * 3 + 0) * 7 + 3)] == float(c.quat(f, model::Head)[0]));
  }
  req.trace_clip = 2;
  CHECK_THAT(test::error_of([&] { evaluate_clips(fx.net, fx.ptrs(), req); }), Catch::Contains("trace clip 2 of 2"));
}

TEST_CASE("html report: one self-contained file; no name in the data can end its script", "[report]") {
  Fixture fx;
  fx.clips[0].name = "a</script><script>alert(1)</script>";
  EvalRequest req;
  req.trace_clip = 0;
  req.max_frames = 20;
  const EvalReport r = evaluate_clips(fx.net, fx.ptrs(), req);
  HtmlReportInput in;
  in.title = "t <b>&";
  in.facts = {{"checkpoint", "x</script>"}};
  in.eval = &r;
  const std::string html = render_html_report(in);
  const std::string bundle(report_bundle());
  // Exactly our two script elements: the data and the inlined bundle; nothing fetched.
  CHECK(count(html, "<script") == 2);
  CHECK(count(html, "</script>") == 2);
  CHECK(html.find("<script src") == std::string::npos);
  CHECK(html.find("<link") == std::string::npos);
  CHECK(html.find(bundle) != std::string::npos);
  CHECK(html.find("<title>t &lt;b&gt;&amp;</title>") != std::string::npos);
  CHECK(html.find("a\\u003c/script\\u003e\\u003cscript\\u003ealert(1)") != std::string::npos);
  // Outside the bundle, no address at all.
  std::string rest = html;
  rest.erase(rest.find(bundle), bundle.size());
  CHECK(rest.find("http") == std::string::npos);
  // NaN (no prediction before the first window) is null, not an invalid token.
  CHECK(rest.find("nan") == std::string::npos);
  CHECK(rest.find("\"pred\":[null,") != std::string::npos);
}

TEST_CASE("html report: training logs read strictly, long logs averaged in runs of steps", "[report]") {
  const fs::path dir = fs::temp_directory_path() / "diva_html_report_test";
  fs::remove_all(dir);
  fs::create_directories(dir);
  // Missing files: empty tables.
  TrainingLog none = read_training_log(dir.string());
  CHECK(none.train.empty());
  CHECK(none.val.empty());
  {
    std::ofstream f(dir / "train_log.csv");
    f << "step,lr,total,full\n";
    for (int s = 1; s <= 2500; ++s) f << s << ",0.001," << s << ",nan\n";
    std::ofstream v(dir / "val_log.csv");
    v << "step,blend_MJPE\n10,5.5\n20,4.25\n";
  }
  TrainingLog log = read_training_log(dir.string());
  REQUIRE(log.train.rows.size() == 2500);
  CHECK(log.train.columns == std::vector<std::string>{"step", "lr", "total", "full"});
  CHECK(std::isnan(log.train.rows[0][3]));
  HtmlReportInput in;
  in.log = log;
  in.max_points = 1000;
  const std::string html = render_html_report(in);
  // 2500 rows -> runs of 3 steps: the step of a run is its last, the value its mean.
  CHECK(html.find("\"train\":{\"steps\":[3,6,9,") != std::string::npos);
  CHECK(html.find("\"bucket\":3") != std::string::npos);
  CHECK(html.find("\"total\":[2,5,8,") != std::string::npos);
  CHECK(html.find("\"full\":[null,null,") != std::string::npos);
  CHECK(html.find("\"val\":{\"steps\":[10,20],\"bucket\":1,\"series\":{\"blend_MJPE\":[5.5,4.25]}}") != std::string::npos);
  {
    std::ofstream f(dir / "train_log.csv");
    f << "step,lr,total\n1,0.1,2\n2,0.1,oops\n";
  }
  const std::string e = test::error_of([&] { read_training_log(dir.string()); });
  CHECK_THAT(e, Catch::Contains("train_log.csv:3") && Catch::Contains("column 'total'") && Catch::Contains("'oops'"));
  {
    std::ofstream f(dir / "train_log.csv");
    f << "step,lr\n1,0.1,2\n";
  }
  CHECK_THAT(test::error_of([&] { read_training_log(dir.string()); }), Catch::Contains("3 cells, the header has 2"));
}

TEST_CASE("html report: the compiled-in bundle is the committed src/train/web/report.bundle.js", "[report]") {
  const std::string file = slurp(fs::path(DIVA_SOURCE_DIR) / "src/train/web/report.bundle.js");
  REQUIRE(file.size() > 100000);
  CHECK(std::string(report_bundle()) == file);
  CHECK(file.find("</script") == std::string::npos);
}
