#include "nn/tape.h"

#include <atomic>
#include <sstream>

#include "nn/ops/elementwise.h"

namespace diva::nn {

namespace {
thread_local bool t_grad_enabled = true;
std::atomic<uint64_t> g_epoch{1};
}  // namespace

bool grad_enabled() { return t_grad_enabled; }
NoGrad::NoGrad() : prev_(t_grad_enabled) { t_grad_enabled = false; }
NoGrad::~NoGrad() { t_grad_enabled = prev_; }

Tape::Tape() : epoch_(g_epoch.fetch_add(1)) {}

Tape& Tape::current() {
  thread_local Tape tape;
  return tape;
}

bool Tape::tracked(const Tensor& t) const {
  if (!t.defined()) return false;
  const TensorImpl* i = t.impl();
  return (i->tape_epoch == epoch_ && i->tape_slot >= 0) || i->requires_grad;
}

bool Tape::wants(std::initializer_list<const Tensor*> inputs) const {
  if (!t_grad_enabled) return false;
  for (const Tensor* t : inputs)
    if (tracked(*t)) return true;
  return false;
}

int64_t Tape::new_slot(const Shape& shape) {
  slots_.emplace_back();
  slots_.back().shape = shape;
  return int64_t(slots_.size()) - 1;
}

int64_t Tape::slot_of(const Tensor& t) {
  TensorImpl* i = t.impl();
  if (i->tape_epoch == epoch_ && i->tape_slot >= 0) return i->tape_slot;
  if (!i->requires_grad) return -1;
  const int64_t s = new_slot(i->shape);
  slots_[s].leaf = t.impl_ptr();
  i->tape_epoch = epoch_;
  i->tape_slot = s;
  return s;
}

void Tape::record_impl(const char* op, const Tensor* const* inputs, size_t n, Tensor& out,
                       BackwardFn fn) {
  if (!t_grad_enabled) return;
  bool any = false;
  for (size_t k = 0; k < n; ++k) any = any || tracked(*inputs[k]);
  if (!any) return;
  Node node;
  node.op = op;
  node.in_slots.resize(n);
  node.in_shapes.resize(n);
  for (size_t k = 0; k < n; ++k) {
    node.in_slots[k] = inputs[k]->defined() ? slot_of(*inputs[k]) : -1;
    node.in_shapes[k] = inputs[k]->defined() ? inputs[k]->shape() : Shape{};
  }
  node.out_slot = new_slot(out.shape());
  node.fn = std::move(fn);
  TensorImpl* o = out.impl();
  o->tape_epoch = epoch_;
  o->tape_slot = node.out_slot;
  o->requires_grad = true;
  nodes_.push_back(std::move(node));
}

void Tape::record(const char* op, std::initializer_list<const Tensor*> inputs, Tensor& out,
                  BackwardFn fn) {
  record_impl(op, inputs.begin(), inputs.size(), out, std::move(fn));
}

void Tape::record(const char* op, const std::vector<Tensor>& inputs, Tensor& out, BackwardFn fn) {
  std::vector<const Tensor*> ptrs;
  ptrs.reserve(inputs.size());
  for (const Tensor& t : inputs) ptrs.push_back(&t);
  record_impl(op, ptrs.data(), ptrs.size(), out, std::move(fn));
}

void Tape::accumulate(int64_t slot, const Tensor& g, const char* op, size_t node, int input) {
  Slot& s = slots_[slot];
  DIVA_CHECK(g.defined(), "backward of ", op, " #", node, ": undefined gradient for input ", input);
  DIVA_CHECK(g.shape() == s.shape, "backward of ", op, " #", node, ": gradient of input ", input,
             " has shape ", g.shape(), ", the input has shape ", s.shape);
  DIVA_CHECK(!s.grad.defined() || s.grad.dtype() == g.dtype(), "backward of ", op, " #", node,
             ": gradient dtype ", dtype_name(g.dtype()), " for input ", input, " of dtype ",
             dtype_name(s.grad.dtype()));
  if (!s.grad.defined()) {
    // Adopt without copying; copy on the first in-place update (the closure may have
    // handed the same tensor to several inputs, or a view of grad_out).
    s.grad = g;
    s.owned = false;
    return;
  }
  if (!s.owned) {
    s.grad = s.grad.clone();
    s.owned = true;
  }
  ops::add_(s.grad, g);
}

bool BackwardCtx::needs(int i) const {
  DIVA_CHECK(i >= 0 && i < n_in_, op_, ": input index ", i, " out of range");
  return in_slots_[i] >= 0;
}

void BackwardCtx::add(int i, const Tensor& g) {
  DIVA_CHECK(i >= 0 && i < n_in_, op_, ": input index ", i, " out of range");
  if (in_slots_[i] < 0) return;
  tape_->accumulate(in_slots_[i], g, op_, node_index_, i);
}

void Tape::backward(const Tensor& loss, const std::function<void(const TensorImpl*)>& on_leaf_ready) {
  DIVA_CHECK(loss.defined() && loss.numel() == 1, "backward: the loss must be a single value, got ",
             loss.defined() ? loss.shape().str() : std::string("undefined"));
  TensorImpl* li = loss.impl();
  DIVA_CHECK(li->tape_epoch == epoch_ && li->tape_slot >= 0,
             "backward: the loss was not computed from anything that requires a gradient");
  NoGrad guard;
  Slot& ls = slots_[li->tape_slot];
  ls.grad = Tensor::ones(loss.shape(), loss.dtype());
  ls.owned = true;
  // A leaf's gradient is final once the walk has passed the first node that uses it.
  std::vector<std::vector<int64_t>> ready_after;
  std::vector<char> delivered;
  if (on_leaf_ready) {
    ready_after.resize(nodes_.size());
    delivered.assign(slots_.size(), 0);
    std::vector<char> seen(slots_.size(), 0);
    for (size_t n = 0; n < nodes_.size(); ++n)
      for (int64_t s : nodes_[n].in_slots)
        if (s >= 0 && slots_[size_t(s)].leaf && !seen[size_t(s)]) {
          seen[size_t(s)] = 1;
          ready_after[n].push_back(s);
        }
  }
  auto deliver = [&](Slot& s) {
    if (!s.grad.defined()) return;
    TensorImpl* leaf = s.leaf.get();
    if (!leaf->grad.defined()) {
      leaf->grad = s.owned ? s.grad : s.grad.clone();
    } else {
      ops::add_(leaf->grad, s.grad);
    }
  };
  for (size_t n = nodes_.size(); n-- > 0;) {
    Node& node = nodes_[n];
    Slot& out = slots_[node.out_slot];
    if (out.grad.defined()) {  // else it does not reach the loss
      Tensor gout = out.grad;
      BackwardCtx ctx;
      ctx.tape_ = this;
      ctx.gout_ = &gout;
      ctx.in_slots_ = node.in_slots.data();
      ctx.in_shapes_ = node.in_shapes.data();
      ctx.n_in_ = int(node.in_slots.size());
      ctx.op_ = node.op;
      ctx.node_index_ = n;
      try {
        node.fn(ctx);
      } catch (const Error& e) {
        clear();
        throw Error(std::string("in backward of ") + node.op + " #" + std::to_string(n) + ": " +
                    e.what());
      }
      slots_[node.out_slot].grad = Tensor();  // free as we go
    }
    node.fn = nullptr;  // drops saved activations
    if (!on_leaf_ready) continue;
    for (int64_t s : ready_after[n]) {
      deliver(slots_[size_t(s)]);
      delivered[size_t(s)] = 1;
      on_leaf_ready(slots_[size_t(s)].leaf.get());
    }
  }
  for (size_t i = 0; i < slots_.size(); ++i)
    if (slots_[i].leaf && (delivered.empty() || !delivered[i])) deliver(slots_[i]);
  clear();
}

void Tape::clear() {
  nodes_.clear();
  slots_.clear();
  epoch_ = g_epoch.fetch_add(1);
}

std::string Tape::dump() const {
  std::ostringstream os;
  for (size_t n = 0; n < nodes_.size(); ++n) {
    const Node& node = nodes_[n];
    os << "#" << n << " " << node.op << " ->" << slots_[node.out_slot].shape << " <-";
    for (const Shape& s : node.in_shapes) os << " " << s;
    os << "\n";
  }
  return os.str();
}

void backward(const Tensor& loss, const std::function<void(const TensorImpl*)>& on_leaf_ready) {
  Tape::current().backward(loss, on_leaf_ready);
}

}  // namespace diva::nn
