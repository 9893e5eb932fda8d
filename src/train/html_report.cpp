#include "train/html_report.h"

#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "data/synth.h"
#include "data/windows.h"
#include "model/model_file.h"
#include "model/skeleton.h"
#include "nn/file_io.h"

namespace diva::train {

namespace {

// ---- JSON, written for a <script type="application/json"> element: no "<" ever appears
// (strings escape it), so no clip or category name can end the element early.

class Json {
 public:
  Json& raw(const std::string& s) {
    sep();
    out_ += s;
    return *this;
  }
  Json& str(const std::string& s) {
    sep();
    out_ += quote(s);
    return *this;
  }
  // A finite number with at most `digits` significant digits (fixed decimals when
  // decimals >= 0); null otherwise (NaN: no value, as JSON has no NaN).
  Json& num(double v, int digits = 7, int decimals = -1) {
    sep();
    if (!std::isfinite(v)) {
      out_ += "null";
      return *this;
    }
    char buf[40];
    if (decimals >= 0) {
      std::snprintf(buf, sizeof buf, "%.*f", decimals, v);
      trim(buf);
    } else {
      std::snprintf(buf, sizeof buf, "%.*g", digits, v);
    }
    out_ += buf;
    return *this;
  }
  Json& key(const std::string& k) {
    sep();
    out_ += quote(k) + ":";
    fresh_ = true;
    return *this;
  }
  Json& open(char c) {
    sep();
    out_ += c;
    fresh_ = true;
    return *this;
  }
  Json& close(char c) {
    out_ += c;
    fresh_ = false;
    return *this;
  }
  template <class T>
  Json& nums(const std::vector<T>& v, int digits = 7, int decimals = -1) {
    open('[');
    for (const T& x : v) num(double(x), digits, decimals);
    return close(']');
  }
  Json& strs(const std::vector<std::string>& v) {
    open('[');
    for (const std::string& s : v) str(s);
    return close(']');
  }
  const std::string& text() const { return out_; }

 private:
  static void trim(char* b) {  // "1.2300" -> "1.23", "2.000" -> "2", "-0" -> "0"
    std::string s(b);
    if (s.find('.') != std::string::npos) {
      while (s.back() == '0') s.pop_back();
      if (s.back() == '.') s.pop_back();
    }
    if (s == "-0") s = "0";
    std::snprintf(b, 40, "%s", s.c_str());
  }
  static std::string quote(const std::string& s) {
    std::string o = "\"";
    for (unsigned char c : s) {
      if (c == '"' || c == '\\') {
        o += '\\';
        o += char(c);
      } else if (c < 0x20 || c == '<' || c == '>' || c == '&') {
        char b[8];
        std::snprintf(b, sizeof b, "\\u%04x", c);
        o += b;
      } else {
        o += char(c);
      }
    }
    return o + "\"";
  }
  void sep() {
    if (!fresh_ && !out_.empty() && out_.back() != ':') out_ += ',';
    fresh_ = false;
  }
  std::string out_;
  bool fresh_ = true;
};

std::string html_escape(const std::string& s) {
  std::string o;
  for (char c : s) {
    if (c == '<') o += "&lt;";
    else if (c == '>') o += "&gt;";
    else if (c == '&') o += "&amp;";
    else if (c == '"') o += "&quot;";
    else o += c;
  }
  return o;
}

// ---- training logs

TrainingLog::Table read_csv(const std::string& path) {
  TrainingLog::Table t;
  std::ifstream f(path);
  if (!f) return t;
  std::string line;
  int64_t lineno = 0;
  auto split = [](const std::string& l) {
    std::vector<std::string> cells(1);
    for (char c : l) {
      if (c == ',') cells.emplace_back();
      else if (c != '\r') cells.back() += c;
    }
    return cells;
  };
  while (std::getline(f, line)) {
    ++lineno;
    if (line.empty() || line == "\r") continue;
    std::vector<std::string> cells = split(line);
    if (t.columns.empty()) {
      t.columns = cells;
      DIVA_CHECK(t.columns[0] == "step", path, ":", lineno, ": the first column is '", t.columns[0],
                 "'; a training log starts with 'step'");
      continue;
    }
    DIVA_CHECK(cells.size() == t.columns.size(), path, ":", lineno, ": ", cells.size(), " cells, the header has ",
               t.columns.size());
    std::vector<double> row(cells.size());
    for (size_t i = 0; i < cells.size(); ++i) {
      char* end = nullptr;
      row[i] = std::strtod(cells[i].c_str(), &end);
      DIVA_CHECK(!cells[i].empty() && end && *end == '\0', path, ":", lineno, ": column '", t.columns[i], "' holds '",
                 cells[i], "', not a number");
    }
    t.rows.push_back(std::move(row));
  }
  return t;
}

// A table as {"steps": [...], "bucket": n, "series": {column: [...]}}, its rows averaged in
// runs of `bucket` consecutive rows so that at most max_points remain.
void table_json(Json& j, const TrainingLog::Table& t, int max_points) {
  const size_t n = t.rows.size(), bucket = std::max<size_t>(1, (n + size_t(max_points) - 1) / size_t(std::max(1, max_points)));
  std::vector<std::vector<double>> cols(t.columns.size());
  for (size_t a = 0; a < n; a += bucket) {
    const size_t b = std::min(n, a + bucket);
    for (size_t c = 0; c < t.columns.size(); ++c) {
      double s = 0;
      int k = 0;
      for (size_t r = a; r < b; ++r)
        if (std::isfinite(t.rows[r][c])) s += t.rows[r][c], ++k;
      // Steps: the run's last step stands for it.
      cols[c].push_back(c == 0 ? t.rows[b - 1][0] : k ? s / k : NAN);
    }
  }
  j.open('{').key("steps").nums(cols[0]).key("bucket").num(double(bucket)).key("series").open('{');
  for (size_t c = 1; c < t.columns.size(); ++c) j.key(t.columns[c]).nums(cols[c], 5);
  j.close('}').close('}');
}

// ---- evaluation

void metrics_row(Json& j, const std::string& label, const Metrics& m, const std::vector<std::string>& cols) {
  j.open('{').key("label").str(label).key("values").open('[');
  for (const std::string& c : cols)
    for (const auto& [n, v] : m.named())
      if (n == c) j.num(v, 4);
  j.close(']').close('}');
}

void eval_json(Json& j, const EvalReport& r) {
  j.open('{');
  j.key("model").str(r.model_label).key("split").str(r.split).key("clips").num(r.clips).key("frames").num(double(r.frames));
  j.key("z").str(r.sample_z ? "z ~ N(0, I), seeded" : "z = 0");
  j.key("oracle_contacts").raw(r.oracle_contacts ? "true" : "false");
  const std::vector<std::string> t2 = {"MPPE", "MPRE", "MJPE", "MJRE", "ContAcc", "MUJPE", "MUJRE", "MLJPE", "MLJRE"};
  j.key("table2").open('{').key("columns").strs(t2).key("rows").open('[');
  metrics_row(j, r.model_label, r.blend, t2);
  if (r.has_calibrated) metrics_row(j, r.model_label + "* (calibrated skeleton)", r.calibrated, t2);
  if (r.baseline.frames) metrics_row(j, "mean pose (baseline)", r.baseline, t2);
  j.close(']').close('}');
  const std::vector<std::string> t5 = {"MPPE", "MJPE", "ContAcc", "MPJVE", "Jitter"};
  j.key("table5").open('{').key("columns").strs(t5).key("rows").open('[');
  if (r.proj.frames) metrics_row(j, "R_proj", r.proj, t5), metrics_row(j, "R_traj", r.traj, t5);
  metrics_row(j, r.proj.frames ? "R_proj,traj (blend)" : r.model_label, r.blend, t5);
  j.close(']').key("jitter_gt").num(r.blend.jitter_gt, 4).close('}');

  std::vector<std::string> cat_names;
  std::vector<double> frames, mppe, mjpe, mljpe, cacc;
  for (const auto& [c, m] : r.by_category) {
    cat_names.push_back(c >= 0 && c < int(r.category_names.size()) ? r.category_names[size_t(c)] : "?");
    frames.push_back(double(m.frames));
    mppe.push_back(m.mppe), mjpe.push_back(m.mjpe), mljpe.push_back(m.mljpe), cacc.push_back(m.contact_acc);
  }
  j.key("categories").open('{').key("names").strs(cat_names).key("frames").nums(frames);
  j.key("MPPE").nums(mppe, 4).key("MJPE").nums(mjpe, 4).key("MLJPE").nums(mljpe, 4).key("ContAcc").nums(cacc, 4);
  j.close('}');
  std::vector<std::string> seg_names;
  std::vector<double> sp, sr;
  for (size_t s = 0; s < r.by_segment.size(); ++s) {
    seg_names.emplace_back(model::segment_names()[s]);
    sp.push_back(r.by_segment[s].first);
    sr.push_back(r.by_segment[s].second);
  }
  j.key("segments").open('{').key("names").strs(seg_names).key("position_cm").nums(sp, 4).key("rotation_deg").nums(sr, 4);
  j.close('}');

  j.key("clip");
  const ClipTrace& t = r.trace;
  if (!t.defined()) {
    j.raw("null");
  } else {
    std::vector<std::string> segs, trackers;
    for (auto n : model::segment_names()) segs.emplace_back(n);
    for (auto n : model::tracker_names()) trackers.emplace_back(n);
    const auto& parents = model::segment_parents();
    j.open('{').key("name").str(t.name).key("fps").num(t.fps).key("frames").num(double(t.frames));
    j.key("first_predicted").num(double(t.first_predicted)).key("segments").strs(segs);
    j.key("parents").nums(std::vector<int>(parents.begin(), parents.end()));
    j.key("trackers").strs(trackers);
    j.key("gt").nums(t.gt, 7, 4).key("pred").nums(t.pred, 7, 4).key("tracker_pose").nums(t.trackers, 7, 4);
    j.key("contact_gt").nums(t.gt_contact, 7, 0).key("contact_pred").nums(t.pred_contact, 7, 3);
    j.key("category_names").strs(t.category_names).key("category").nums(t.category);
    j.close('}');
  }
  j.close('}');
}

}  // namespace

TrainingLog read_training_log(const std::string& dir) {
  TrainingLog l;
  l.dir = dir;
  l.train = read_csv(dir + "/train_log.csv");
  l.val = read_csv(dir + "/val_log.csv");
  return l;
}

std::string render_html_report(const HtmlReportInput& in) {
  Json j;
  j.open('{').key("title").str(in.title).key("facts").open('[');
  for (const auto& [k, v] : in.facts) j.open('[').str(k).str(v).close(']');
  j.close(']');
  j.key("eval");
  if (in.eval) eval_json(j, *in.eval);
  else j.raw("null");
  j.key("train");
  if (in.log.train.empty()) j.raw("null");
  else table_json(j, in.log.train, in.max_points);
  j.key("val");
  if (in.log.val.empty()) j.raw("null");
  else table_json(j, in.log.val, in.max_points);
  j.key("log_dir").str(in.log.dir);
  j.close('}');
  std::string html;
  const std::string_view bundle = report_bundle();
  html.reserve(j.text().size() + bundle.size() + 1024);
  html += "<!doctype html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
          "<meta name=\"viewport\" content=\"width=device-width, initial-scale=1\">\n<title>";
  html += html_escape(in.title);
  html += "</title>\n</head>\n<body>\n<noscript>This report draws its charts and viewer with JavaScript.</noscript>\n"
          "<script type=\"application/json\" id=\"diva-report-data\">";
  html += j.text();
  html += "</script>\n<script>\n";
  html += bundle;
  html += "\n</script>\n</body>\n</html>\n";
  return html;
}

void write_html_report(const std::string& path, const HtmlReportInput& in) {
  nn::write_file_atomically(path, render_html_report(in));
}

std::string write_run_report(const TrainConfig& cfg, const TrainSummary& s) {
  const std::string ckpt = s.best_checkpoint.empty() ? s.last_checkpoint : s.best_checkpoint;
  HtmlReportInput in;
  in.title = "DivaTrack training run: " + cfg.model.name + " (" + cfg.train.out_dir + ")";
  in.log = read_training_log(cfg.train.out_dir);
  in.facts = {{"run", cfg.train.out_dir}, {"config", cfg.model.name}, {"steps", std::to_string(s.end_step)},
              {"data", s.data_dir}};
  EvalReport r;
  if (!ckpt.empty() && std::filesystem::exists(ckpt)) {
    model::LoadedFModel lm = model::load_fmodel(ckpt);
    // Without a validation split the report has the training curves only; a broken clip
    // of one is an error.
    bool has_val = false;
    for (const data::ManifestEntry& e : data::read_manifest(s.data_dir + "/manifest.tsv")) has_val = has_val || e.split == "val";
    std::vector<data::Clip> clips;
    if (has_val) clips = data::load_split(s.data_dir, "val");
    if (int(clips.size()) > cfg.eval.val_clips) clips.resize(size_t(std::max(0, cfg.eval.val_clips)));
    if (!clips.empty()) {
      std::vector<const data::Clip*> ptrs;
      for (const data::Clip& c : clips) ptrs.push_back(&c);
      EvalRequest req;
      req.max_frames = cfg.eval.val_max_frames;
      req.sample_z = cfg.cvae.sample_z;
      req.seed = cfg.train.seed + 11;
      req.use_contacts = cfg.model.use_contacts;
      req.features.accel = cfg.model.features.accel;
      req.mean_pose = lm.mean_pose;
      req.trace_clip = 0;
      r = evaluate_clips(*lm.model, ptrs, req);
      r.checkpoint = ckpt;
      r.data_dir = s.data_dir;
      r.split = "val";
      in.eval = &r;
      in.facts.emplace_back("evaluated", ckpt + " (step " + std::to_string(lm.step) + "), " +
                                             std::to_string(clips.size()) + " validation clips");
    }
  }
  const std::string path = cfg.train.out_dir + "/report.html";
  write_html_report(path, in);
  return path;
}

}  // namespace diva::train
