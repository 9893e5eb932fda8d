#pragma once
// The processes of a data-parallel training run (issue 16): `mpirun -np N divatrain train`.
// Each rank computes the gradients of its chunks of every global batch; the sums are
// formed in one fixed binary tree over the batch's chunks, whatever N is, so N = 1, 2, 4
// ranks give bitwise the same weights (docs/DISTRIBUTED.md).
//
// The tree: a batch of K = 2^k chunks; rank r of N = 2^n holds chunks [r K/N, (r+1) K/N),
// a complete subtree, and sums it locally with TreeSum. The ranks then combine their
// subtrees by recursive halving (a reduce-scatter whose step d adds the partial sums of
// ranks r and r xor d: the tree's next level) and recursive doubling (an all-gather that
// only copies). Each rank sends and receives 2 (N-1)/N of the vector, as a ring
// all-reduce does, and every element is the same sum of the same leaves in the same
// tree: floating-point addition is commutative, and the tree fixes the association.
//
// A build without MPI (DIVA_MPI=OFF or no MPI found) has only the world of one process.
#include <cstdint>
#include <memory>
#include <string>
#include <thread>
#include <vector>

namespace diva::train::dist {

class World {
 public:
  // join: joins the MPI job when an MPI launcher (mpirun, srun) started this process;
  // otherwise (join false, or a build without MPI) a world of one. At most one joining
  // World per process, made in main.
  explicit World(bool join = true);
  // A world of one, for code that runs the same alone and as a rank.
  static const World& alone();
  ~World();
  World(const World&) = delete;
  World& operator=(const World&) = delete;

  int rank() const { return rank_; }
  int size() const { return size_; }
  bool distributed() const { return size_ > 1; }
  // Ranks on this node (threads per rank default to the cores over this count).
  int local_size() const { return local_size_; }
  // Whether this binary can join an MPI job at all.
  static bool built_with_mpi();
  // The MPI library's name and version ("Open MPI v4.1.4, ..."), or "no MPI".
  static std::string library();

  // x (n floats, the same n on every rank): every rank's x becomes the sum of all ranks'
  // x, combined in the fixed tree above (size() a power of two).
  void tree_allreduce(float* x, int64_t n) const;
  // Every rank's n doubles, in rank order (n the same on every rank).
  std::vector<double> allgather(const double* x, int64_t n) const;
  // The largest v of all ranks (a flag every rank must agree on: stop, failed).
  int max(int v) const;
  void barrier() const;
  // A rank that cannot go on: prints "divatrain: rank R of N: error: <what>" and ends the
  // whole job (MPI_Abort), so that no rank waits forever for it. Only in an MPI job (the
  // app calls it; the library itself reports errors by throwing, as everywhere).
  [[noreturn]] void abort(const std::string& what) const;

  // Seconds spent in tree_allreduce, allgather and max since the last call (the step's
  // communication time, for the log and the scaling benchmark).
  double take_comm_seconds() const;
  // Whether a second thread may make the MPI calls while this one computes (the MPI
  // library gave MPI_THREAD_SERIALIZED or more): Reducer's overlap.
  bool can_overlap() const { return overlap_; }

 private:
  int rank_ = 0, size_ = 1, local_size_ = 1;
  bool joined_ = false, overlap_ = false;
  mutable double comm_seconds_ = 0;
  mutable std::vector<float> scratch_;  // tree_allreduce's receive buffer
};

// Ranges of one vector summed across the ranks (World::tree_allreduce) on a thread of its
// own, in the order they are handed over, while the calling thread goes on: a step hands
// over each bucket of gradients as the backward pass finishes it (as PyTorch's DDP does).
// Between the first add() and finish() the calling thread makes no MPI call. In a world of
// one, or without can_overlap(), add() reduces at once.
class Reducer {
 public:
  Reducer(const World& world, float* x);
  // finish(), then the thread ends; when an exception is leaving the scope the thread is
  // let go instead (it may wait in MPI for ranks that never come; the job is ended by the
  // app's World::abort).
  ~Reducer();
  Reducer(const Reducer&) = delete;
  Reducer& operator=(const Reducer&) = delete;
  void add(int64_t lo, int64_t hi);  // x[lo, hi)
  // Waits until every range handed over is reduced. (The time spent reducing is counted
  // by the World: take_comm_seconds.)
  void finish();
  struct State;

 private:
  const World& world_;
  float* x_;
  std::shared_ptr<State> st_;
  std::thread thread_;
};

// The pairwise sum of 2^k vectors of n floats, pushed in order: the complete binary tree
// over them (a binary counter: at most k + 1 partial sums are held at a time).
class TreeSum {
 public:
  explicit TreeSum(int64_t n) : n_(n) {}
  void push(const float* v);
  int64_t count() const { return count_; }
  int64_t size() const { return n_; }
  // The sum (count() a power of two, at least 1); the pushes start again after it (the
  // buffers are kept: the reference is good until the next push).
  const std::vector<float>& take();
  // Elements [lo, hi) of the sum that pushing `last` would complete (count() + 1 a power
  // of two) into out[lo, hi), without pushing it: the same values take() would give, a
  // range at a time (a bucket whose gradients are final). reset() when all are done.
  void finish_range(const float* last, int64_t lo, int64_t hi, float* out) const;
  void reset();

 private:
  int64_t n_, count_ = 0;
  std::vector<std::vector<float>> level_;  // level_[l]: the sum of 2^l vectors when held_[l]
  std::vector<char> held_;
};

}  // namespace diva::train::dist
