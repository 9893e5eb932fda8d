#pragma once
// The HTML report (`divaeval --html`, and `divatrain train` at the end of a run): one
// self-contained file that opens offline. It holds the data as JSON and the bundled
// viewer (three.js) and chart (Chart.js) code, compiled into this library from the
// committed src/train/web/report.bundle.js (made from tools/web/src by tools/web/build.mjs;
// the C++ build needs no Node.js). Sections: the run (checkpoint, config, data), the Table
// 2 / Table 5 metrics, every Eq. 1 term and the validation metrics over the training
// steps, per-category and per-segment error bars, a clip's contact timeline (predicted vs
// ground truth) and a 3D viewer of that clip (ground truth and prediction side by side or
// overlaid, play / pause / scrub, the three trackers, contacts on the feet).
#include <string>
#include <string_view>
#include <utility>
#include <vector>

#include "train/config.h"
#include "train/report.h"
#include "train/trainer.h"

namespace diva::train {

// A run's train_log.csv (step, lr, total, the Eq. 1 terms, grad_norm) and val_log.csv
// (step, then <set>_<metric> columns), as written by train_fmodel.
struct TrainingLog {
  struct Table {
    std::vector<std::string> columns;
    std::vector<std::vector<double>> rows;
    bool empty() const { return rows.empty(); }
  };
  std::string dir;
  Table train, val;
};

// Reads dir/train_log.csv and dir/val_log.csv. A missing file leaves its table empty; a
// malformed one is an error naming the file, the line and the column.
TrainingLog read_training_log(const std::string& dir);

struct HtmlReportInput {
  std::string title = "DivaTrack report";
  std::vector<std::pair<std::string, std::string>> facts;  // (label, value), shown at the top
  const EvalReport* eval = nullptr;  // null: no evaluation sections
  TrainingLog log;
  int max_points = 1000;  // per curve: longer logs are averaged over equal runs of steps
};

// The whole document.
std::string render_html_report(const HtmlReportInput& in);
// Written atomically.
void write_html_report(const std::string& path, const HtmlReportInput& in);

// The bundled viewer and chart code (the committed asset, compiled in).
std::string_view report_bundle();

// The report of a finished (or stopped) training run: its best checkpoint (else the last)
// evaluated on the first eval.val_clips validation clips (eval.val_max_frames frames
// each; the first clip traced for the viewer), the run's logs, into out_dir/report.html.
// Returns the path.
std::string write_run_report(const TrainConfig& cfg, const TrainSummary& s);

}  // namespace diva::train
