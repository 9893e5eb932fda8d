#pragma once
// Reverse-mode autograd on a define-by-run tape.
//
// The tape is a flat list of nodes in record order, which is a topological order.
// backward() walks it in reverse with no recursion. Every value that takes part gets a
// slot; gradients live in the tape, indexed by slot, and accumulate (+=) with a shape
// check. Leaves (tensors with requires_grad) receive their gradient in Tensor::grad()
// when backward() finishes. A node is recorded only when one of its inputs needs a
// gradient and recording is on (see NoGrad).
//
// Each thread has its own tape (Tape::current()). Inference threads use NoGrad.
#include <functional>
#include <initializer_list>
#include <string>
#include <vector>

#include "nn/tensor.h"

namespace diva::nn {

class Tape;

// What a node's backward closure sees: the gradient of its output and a way to add the
// gradient of each input. add() checks the shape against the input's and accumulates.
class BackwardCtx {
 public:
  const Tensor& grad_out() const { return *gout_; }
  bool needs(int i) const;
  void add(int i, const Tensor& g);

 private:
  friend class Tape;
  Tape* tape_ = nullptr;
  const Tensor* gout_ = nullptr;
  const int64_t* in_slots_ = nullptr;
  const Shape* in_shapes_ = nullptr;
  int n_in_ = 0;
  const char* op_ = "";
  size_t node_index_ = 0;
};

using BackwardFn = std::function<void(BackwardCtx&)>;

class Tape {
 public:
  Tape();
  static Tape& current();

  // True when recording is on and any input is tracked (a leaf with requires_grad, or a
  // value recorded on this tape). Ops use it to skip saving what backward would need.
  bool wants(std::initializer_list<const Tensor*> inputs) const;
  // Records `out = op(inputs)` with its backward; a no-op unless wants(inputs).
  void record(const char* op, std::initializer_list<const Tensor*> inputs, Tensor& out,
              BackwardFn fn);
  void record(const char* op, const std::vector<Tensor>& inputs, Tensor& out, BackwardFn fn);

  // Backpropagates from a one-element loss, fills leaf gradients, then clears the tape.
  // on_leaf_ready (optional): called for each leaf as soon as its gradient is final (the
  // walk has passed the first node that used it), with its Tensor::grad() already set
  // (undefined when it does not reach the loss), while the walk goes on: what a
  // data-parallel step reduces early, overlapping the rest of the backward (train/dist.h).
  void backward(const Tensor& loss, const std::function<void(const TensorImpl*)>& on_leaf_ready = {});
  // Drops every node and gradient (also done by backward()).
  void clear();

  size_t num_nodes() const { return nodes_.size(); }
  std::string dump() const;  // one line per node: "#12 matmul (256, 29, 256) ..."

 private:
  friend class BackwardCtx;
  struct Node {
    const char* op;
    std::vector<int64_t> in_slots;
    std::vector<Shape> in_shapes;
    int64_t out_slot;
    BackwardFn fn;
  };
  struct Slot {
    Tensor grad;
    bool owned = false;  // grad is a private buffer that may be updated in place
    Shape shape;
    std::shared_ptr<TensorImpl> leaf;  // set for leaves, which receive Tensor::grad()
  };
  bool tracked(const Tensor& t) const;
  int64_t slot_of(const Tensor& t);
  int64_t new_slot(const Shape& shape);
  void accumulate(int64_t slot, const Tensor& g, const char* op, size_t node, int input);
  void record_impl(const char* op, const Tensor* const* inputs, size_t n, Tensor& out,
                   BackwardFn fn);

  uint64_t epoch_;
  std::vector<Node> nodes_;
  std::vector<Slot> slots_;
};

bool grad_enabled();

// Turns recording off on this thread for the guard's lifetime (inference, optimizer steps,
// backward closures).
class NoGrad {
 public:
  NoGrad();
  ~NoGrad();
  NoGrad(const NoGrad&) = delete;
  NoGrad& operator=(const NoGrad&) = delete;

 private:
  bool prev_;
};

// Convenience: Tape::current().backward(loss, on_leaf_ready).
void backward(const Tensor& loss, const std::function<void(const TensorImpl*)>& on_leaf_ready = {});

}  // namespace diva::nn
