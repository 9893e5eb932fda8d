// The learning test: the loss of a 2-layer transformer with a conv head must fall at
// least 100x on the smoothed, delayed copy task, and training is deterministic.
#include <catch2/catch.hpp>

#include <numeric>

#include "train/copy_task.h"

using diva::train::CopyTaskOptions;
using diva::train::train_copy_task;

TEST_CASE("learning: transformer + conv head learns a smoothed delayed copy (loss falls 100x)", "[learning]") {
  CopyTaskOptions o;
  o.steps = 400;
  const std::vector<double> losses = train_copy_task(o);
  const double first = std::accumulate(losses.begin(), losses.begin() + 5, 0.0) / 5;
  const double last = std::accumulate(losses.end() - 10, losses.end(), 0.0) / 10;
  INFO("first " << first << " last " << last << " ratio " << first / last);
  CHECK(first / last >= 100.0);
}

TEST_CASE("learning: the same seed and thread count give bitwise-equal losses", "[learning]") {
  CopyTaskOptions o;
  o.steps = 15;
  CHECK(train_copy_task(o) == train_copy_task(o));
  CopyTaskOptions other = o;
  other.seed = 2;
  CHECK(train_copy_task(o) != train_copy_task(other));
}
