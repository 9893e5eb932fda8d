#include "nn/optim.h"

#include <cmath>

#include "nn/hdf5.h"

namespace diva::nn {

Adam::Adam(NamedTensors params, AdamOptions opt) : params_(std::move(params)), opt_(opt) {
  DIVA_CHECK(opt_.lr >= 0 && opt_.eps > 0 && opt_.beta1 >= 0 && opt_.beta1 < 1 && opt_.beta2 >= 0 &&
                 opt_.beta2 < 1 && opt_.weight_decay >= 0,
             "Adam: invalid options lr=", opt_.lr, " betas=(", opt_.beta1, ", ", opt_.beta2, ") eps=",
             opt_.eps, " weight_decay=", opt_.weight_decay);
  for (auto& [name, p] : params_) {
    DIVA_CHECK(state_.count(name) == 0, "Adam: parameter name '", name, "' given twice");
    state_[name] = {Tensor::zeros(p.shape(), p.dtype()), Tensor::zeros(p.shape(), p.dtype())};
  }
}

void Adam::step() {
  ++step_;
  const double bc1 = 1.0 - std::pow(opt_.beta1, double(step_));
  const double bc2 = 1.0 - std::pow(opt_.beta2, double(step_));
  const double step_size = opt_.lr / bc1, sqrt_bc2 = std::sqrt(bc2);
  for (auto& entry : params_) {
    // A named reference, not a structured binding: the lambda below captures it (C++17
    // does not let lambdas capture structured bindings; clang refuses).
    Tensor& p = entry.second;
    Tensor g = p.grad();
    if (!g.defined()) continue;
    Moments& st = state_.at(entry.first);
    if (st.m.dtype() != p.dtype()) {  // the module was converted since construction
      st.m.convert_(p.dtype());
      st.v.convert_(p.dtype());
    }
    const int64_t n = p.numel();
    dispatch(p.dtype(), [&](auto z) {
      using T = decltype(z);
      T* w = p.data<T>();
      const T* gr = g.data<T>();
      T* m = st.m.data<T>();
      T* v = st.v.data<T>();
      const T b1 = T(opt_.beta1), b2 = T(opt_.beta2), wd = T(opt_.weight_decay), eps = T(opt_.eps);
      const T ss = T(step_size), sb2 = T(sqrt_bc2), decay = T(1.0 - opt_.lr * opt_.weight_decay);
      const bool coupled = !opt_.decoupled && opt_.weight_decay != 0;
      const bool decoupled = opt_.decoupled && opt_.weight_decay != 0;
#pragma omp parallel for schedule(static) if (n > (1 << 15))
      for (int64_t i = 0; i < n; ++i) {
        T gi = gr[i];
        if (coupled) gi += wd * w[i];
        if (decoupled) w[i] *= decay;
        m[i] = b1 * m[i] + (T(1) - b1) * gi;
        v[i] = b2 * v[i] + (T(1) - b2) * gi * gi;
        const T denom = std::sqrt(v[i]) / sb2 + eps;
        w[i] -= ss * m[i] / denom;
      }
    });
  }
}

void Adam::zero_grad() {
  for (auto& [name, p] : params_) p.zero_grad();
}

void Adam::save(h5::File& f, const std::string& group) const {
  f.create_group(group);
  for (const auto& [name, st] : state_) {
    f.write_tensor(group + "/m/" + name_to_path(name), st.m);
    f.write_tensor(group + "/v/" + name_to_path(name), st.v);
  }
  f.set_attr(group, "step", step_);
  f.set_attr(group, "lr", opt_.lr);
  f.set_attr(group, "beta1", opt_.beta1);
  f.set_attr(group, "beta2", opt_.beta2);
  f.set_attr(group, "eps", opt_.eps);
  f.set_attr(group, "weight_decay", opt_.weight_decay);
  f.set_attr(group, "type", std::string(opt_.decoupled ? "AdamW" : "Adam"));
}

void Adam::load(const h5::File& f, const std::string& group) {
  DIVA_CHECK(f.exists(group), f.path(), ": no optimizer state (group ", group, ")");
  std::map<std::string, Moments> loaded;
  std::string problems;
  for (const auto& [name, st] : state_) {
    const std::string pm = group + "/m/" + name_to_path(name), pv = group + "/v/" + name_to_path(name);
    if (!f.is_dataset(pm) || !f.is_dataset(pv)) {
      problems += "\n  missing moments for " + name;
      continue;
    }
    const h5::Dims want = st.m.shape().vec();
    if (f.dims(pm) != want || f.dims(pv) != want) {
      problems += "\n  mis-shaped moments for " + name + " (expected " + st.m.shape().str() + ")";
      continue;
    }
    loaded[name] = {f.read_tensor(pm, st.m.dtype(), want), f.read_tensor(pv, st.v.dtype(), want)};
  }
  DIVA_CHECK(problems.empty(), f.path(), ": optimizer state does not match the model:", problems);
  const int64_t step = f.attr_int(group, "step");
  DIVA_CHECK(step >= 0, f.path(), ": optimizer step ", step, " is negative");
  state_ = std::move(loaded);
  step_ = step;
}

double grad_norm(const NamedTensors& params) {
  double total = 0;
  for (const auto& [name, p] : params) {
    Tensor g = p.grad();
    if (!g.defined()) continue;
    dispatch(g.dtype(), [&](auto z) {
      using T = decltype(z);
      const T* d = g.data<T>();
      double s = 0;
      for (int64_t i = 0; i < g.numel(); ++i) s += double(d[i]) * double(d[i]);
      total += s;
    });
  }
  return std::sqrt(total);
}

double clip_grad_norm(const NamedTensors& params, double max_norm) {
  const double norm = grad_norm(params);
  if (!std::isfinite(norm)) return norm;
  const double coef = max_norm / (norm + 1e-6);
  if (coef >= 1.0) return norm;
  for (const auto& [name, p] : params) {
    Tensor g = p.grad();
    if (!g.defined()) continue;
    dispatch(g.dtype(), [&](auto z) {
      using T = decltype(z);
      T* d = g.data<T>();
      for (int64_t i = 0; i < g.numel(); ++i) d[i] = T(double(d[i]) * coef);
    });
  }
  return norm;
}

double LrSchedule::at(int64_t step) const {
  if (warmup_steps > 0 && step < warmup_steps) return base_lr * double(step + 1) / double(warmup_steps);
  switch (kind) {
    case Kind::Constant:
      return base_lr;
    case Kind::Step:
      return base_lr * std::pow(gamma, double((step - warmup_steps) / std::max<int64_t>(1, step_size)));
    case Kind::Cosine: {
      const double span = double(std::max<int64_t>(1, total_steps - warmup_steps));
      const double t = std::min(1.0, double(step - warmup_steps) / span);
      return min_lr + 0.5 * (base_lr - min_lr) * (1.0 + std::cos(M_PI * t));
    }
  }
  return base_lr;
}

LrSchedule::Kind LrSchedule::parse_kind(const std::string& s) {
  if (s == "constant") return Kind::Constant;
  if (s == "step") return Kind::Step;
  if (s == "cosine") return Kind::Cosine;
  DIVA_FAIL("unknown learning-rate schedule '", s, "' (expected constant, step or cosine)");
}

}  // namespace diva::nn
