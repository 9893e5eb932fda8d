#include "train/dist.h"

#include <chrono>
#include <condition_variable>
#include <deque>
#include <exception>
#include <functional>
#include <mutex>
#include <thread>
#include <climits>
#include <cstdint>
#include <cstdio>
#include <cstdlib>

#include "nn/error.h"

#ifdef DIVA_HAVE_MPI
// The C API only: Open MPI's and MPICH's mpi.h pull in their deprecated C++ bindings
// (another library to link) unless told not to.
#define OMPI_SKIP_MPICXX 1
#define MPICH_SKIP_MPICXX 1
#include <mpi.h>
#endif

namespace diva::train::dist {

namespace {

// An MPI launcher's environment: Open MPI's mpirun, MPICH's Hydra, PMIx and Slurm's PMI.
bool launched_by_mpi() {
  for (const char* v : {"OMPI_COMM_WORLD_SIZE", "PMI_SIZE", "PMIX_RANK", "PMI_RANK"})
    if (std::getenv(v) != nullptr) return true;
  return false;
}

bool power_of_two(int64_t v) { return v > 0 && (v & (v - 1)) == 0; }

struct CommTimer {
  explicit CommTimer(double& total) : total(total), t0(std::chrono::steady_clock::now()) {}
  ~CommTimer() { total += std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count(); }
  double& total;
  std::chrono::steady_clock::time_point t0;
};

}  // namespace

bool World::built_with_mpi() {
#ifdef DIVA_HAVE_MPI
  return true;
#else
  return false;
#endif
}

std::string World::library() {
#ifdef DIVA_HAVE_MPI
  char buf[MPI_MAX_LIBRARY_VERSION_STRING];
  int len = 0;
  MPI_Get_library_version(buf, &len);
  std::string s(buf, size_t(len));
  const size_t cut = s.find_first_of("\n,");
  return cut == std::string::npos ? s : s.substr(0, cut);
#else
  return "no MPI";
#endif
}

World::World(bool join) {
  if (!join || !launched_by_mpi()) return;
#ifdef DIVA_HAVE_MPI
  // SERIALIZED: a Reducer's thread makes the calls while the backward pass runs; OpenMP's
  // threads never call MPI.
  int provided = 0;
  MPI_Init_thread(nullptr, nullptr, MPI_THREAD_SERIALIZED, &provided);
  joined_ = true;
  overlap_ = provided >= MPI_THREAD_SERIALIZED;
  MPI_Comm_rank(MPI_COMM_WORLD, &rank_);
  MPI_Comm_size(MPI_COMM_WORLD, &size_);
  MPI_Comm node;
  MPI_Comm_split_type(MPI_COMM_WORLD, MPI_COMM_TYPE_SHARED, rank_, MPI_INFO_NULL, &node);
  MPI_Comm_size(node, &local_size_);
  MPI_Comm_free(&node);
#else
  std::fprintf(stderr,
               "divatrain: started by an MPI launcher, but this build has no MPI (configure with libopenmpi-dev "
               "installed and -DDIVA_MPI=ON); every process trains alone\n");
#endif
}

const World& World::alone() {
  static const World one(false);
  return one;
}

World::~World() {
#ifdef DIVA_HAVE_MPI
  if (joined_) MPI_Finalize();
#endif
}

void World::tree_allreduce(float* x, int64_t n) const {
  if (size_ == 1) return;
#ifdef DIVA_HAVE_MPI
  CommTimer timer(comm_seconds_);
  DIVA_CHECK(power_of_two(size_), "tree_allreduce: ", size_, " ranks; the fixed tree needs a power of two");
  const int N = size_;
  auto seg = [&](int s) { return n * s / N; };  // segment s of N: [seg(s), seg(s + 1))
  auto count = [](int64_t c) {
    DIVA_CHECK(c <= INT_MAX, "tree_allreduce: a message of ", c, " floats is beyond MPI's int count");
    return int(c);
  };
  std::vector<float>& recv = scratch_;  // kept: a fresh buffer per call costs its page faults
  std::vector<std::pair<int, int>> ranges;  // the segment range before each halving
  int lo = 0, hi = N;
  // Reduce-scatter by recursive halving: step d adds the partial sums of r and r ^ d, each
  // over the same leaves, on the half of the current range that r keeps.
  for (int d = 1; d < N; d <<= 1) {
    const int partner = rank_ ^ d, mid = (lo + hi) / 2;
    const bool low = (rank_ & d) == 0;
    const int keep_lo = low ? lo : mid, keep_hi = low ? mid : hi;
    const int send_lo = low ? mid : lo, send_hi = low ? hi : mid;
    const int64_t nk = seg(keep_hi) - seg(keep_lo), ns = seg(send_hi) - seg(send_lo);
    if (recv.size() < size_t(nk)) recv.resize(size_t(nk));
    MPI_Sendrecv(x + seg(send_lo), count(ns), MPI_FLOAT, partner, d, recv.data(), count(nk), MPI_FLOAT, partner, d,
                 MPI_COMM_WORLD, MPI_STATUS_IGNORE);
    float* mine = x + seg(keep_lo);
    for (int64_t i = 0; i < nk; ++i) mine[i] = mine[i] + recv[size_t(i)];
    ranges.emplace_back(lo, hi);
    lo = keep_lo;
    hi = keep_hi;
  }
  // All-gather by recursive doubling: copies only.
  for (int d = N / 2; d >= 1; d >>= 1) {
    const int partner = rank_ ^ d;
    const auto [plo, phi] = ranges.back();
    ranges.pop_back();
    const bool low = lo == plo;  // this rank kept the lower half of [plo, phi)
    const int other_lo = low ? hi : plo, other_hi = low ? phi : lo;
    MPI_Sendrecv(x + seg(lo), count(seg(hi) - seg(lo)), MPI_FLOAT, partner, N + d, x + seg(other_lo),
                 count(seg(other_hi) - seg(other_lo)), MPI_FLOAT, partner, N + d, MPI_COMM_WORLD, MPI_STATUS_IGNORE);
    lo = plo;
    hi = phi;
  }
#else
  (void)x;
  (void)n;
#endif
}

std::vector<double> World::allgather(const double* x, int64_t n) const {
  std::vector<double> all(size_t(n) * size_t(size_));
  if (size_ == 1) {
    std::copy(x, x + n, all.begin());
    return all;
  }
#ifdef DIVA_HAVE_MPI
  CommTimer timer(comm_seconds_);
  DIVA_CHECK(n <= INT_MAX, "allgather: ", n, " values is beyond MPI's int count");
  MPI_Allgather(x, int(n), MPI_DOUBLE, all.data(), int(n), MPI_DOUBLE, MPI_COMM_WORLD);
#endif
  return all;
}

int World::max(int v) const {
  if (size_ == 1) return v;
  int out = v;
#ifdef DIVA_HAVE_MPI
  CommTimer timer(comm_seconds_);
  MPI_Allreduce(&v, &out, 1, MPI_INT, MPI_MAX, MPI_COMM_WORLD);
#endif
  return out;
}

void World::barrier() const {
#ifdef DIVA_HAVE_MPI
  if (size_ > 1) MPI_Barrier(MPI_COMM_WORLD);
#endif
}

void World::abort(const std::string& what) const {
  DIVA_CHECK(joined_, "World::abort outside an MPI job: ", what);
  std::fprintf(stderr, "divatrain: rank %d of %d: error: %s\n", rank_, size_, what.c_str());
  std::fflush(stderr);
#ifdef DIVA_HAVE_MPI
  MPI_Abort(MPI_COMM_WORLD, 1);
#endif
  DIVA_FAIL("MPI_Abort returned: ", what);
}

double World::take_comm_seconds() const {
  const double s = comm_seconds_;
  comm_seconds_ = 0;
  return s;
}

void TreeSum::push(const float* v) {
  // Level l holds the sum of 2^l vectors when held; the carry moves up through the held
  // levels (the older partial sum on the left), in the buffers already there.
  size_t carry = SIZE_MAX;  // the level whose buffer holds the carry, once there is one
  for (size_t l = 0;; ++l) {
    if (l == level_.size()) {
      level_.emplace_back();
      held_.push_back(0);
    }
    if (!held_[l]) {
      if (carry == SIZE_MAX)
        level_[l].assign(v, v + n_);
      else
        std::swap(level_[l], level_[carry]);
      held_[l] = 1;
      break;
    }
    float* lv = level_[l].data();
    const float* c = carry == SIZE_MAX ? v : level_[carry].data();
    for (int64_t i = 0; i < n_; ++i) lv[i] = lv[i] + c[i];
    held_[l] = 0;
    carry = l;
  }
  ++count_;
}

void TreeSum::finish_range(const float* last, int64_t lo, int64_t hi, float* out) const {
  DIVA_CHECK(power_of_two(count_ + 1), "TreeSum: ", count_ + 1, " vectors; the complete tree needs a power of two");
  DIVA_CHECK(0 <= lo && lo <= hi && hi <= n_, "TreeSum::finish_range: [", lo, ", ", hi, ") outside [0, ", n_, ")");
  for (int64_t i = lo; i < hi; ++i) {
    float carry = last[i];
    for (size_t l = 0; l < level_.size(); ++l)
      if (held_[l]) carry = level_[l][size_t(i)] + carry;  // every level below the top is held
    out[i] = carry;
  }
}

void TreeSum::reset() {
  std::fill(held_.begin(), held_.end(), 0);
  count_ = 0;
}

const std::vector<float>& TreeSum::take() {
  DIVA_CHECK(power_of_two(count_), "TreeSum: ", count_, " vectors pushed; the complete tree needs a power of two");
  size_t top = 0;
  while ((int64_t(1) << top) < count_) ++top;
  reset();
  return level_[top];
}

struct Reducer::State {
  std::mutex m;
  std::condition_variable cv;
  std::deque<std::pair<int64_t, int64_t>> queue;
  int64_t pending = 0;  // handed over and not yet reduced
  bool stop = false;
};

namespace {

// The reducing thread: the ranges in the order handed over, until told to stop. It holds
// the state (shared), so that a Reducer left by an error can let it go (see ~Reducer).
void reduce_ranges(const std::shared_ptr<Reducer::State>& st, const World& world, float* x) {
  std::unique_lock<std::mutex> lock(st->m);
  for (;;) {
    st->cv.wait(lock, [&] { return st->stop || !st->queue.empty(); });
    if (st->queue.empty()) return;  // stop
    const auto [lo, hi] = st->queue.front();
    st->queue.pop_front();
    lock.unlock();
    world.tree_allreduce(x + lo, hi - lo);
    lock.lock();
    --st->pending;
    st->cv.notify_all();
  }
}

}  // namespace

Reducer::Reducer(const World& world, float* x) : world_(world), x_(x), st_(std::make_shared<State>()) {
  if (world_.distributed() && world_.can_overlap())
    thread_ = std::thread(reduce_ranges, st_, std::cref(world_), x_);
}

Reducer::~Reducer() {
  if (!thread_.joinable()) return;
  // Left by an error on this rank (the app then ends the job, World::abort): the thread
  // may wait in MPI for ranks that will never come, so it is let go, not waited for.
  const bool unwinding = std::uncaught_exceptions() > 0;
  if (!unwinding) finish();
  {
    std::lock_guard<std::mutex> lock(st_->m);
    st_->stop = true;
    st_->queue.clear();
  }
  st_->cv.notify_all();
  if (unwinding)
    thread_.detach();
  else
    thread_.join();
}

void Reducer::add(int64_t lo, int64_t hi) {
  if (!thread_.joinable()) {
    world_.tree_allreduce(x_ + lo, hi - lo);
    return;
  }
  {
    std::lock_guard<std::mutex> lock(st_->m);
    st_->queue.emplace_back(lo, hi);
    ++st_->pending;
  }
  st_->cv.notify_all();
}

void Reducer::finish() {
  std::unique_lock<std::mutex> lock(st_->m);
  st_->cv.wait(lock, [&] { return st_->pending == 0; });
}

}  // namespace diva::train::dist
