#include "support/gradcheck.h"

#include <cmath>
#include <sstream>

namespace diva::test {

using nn::Tensor;

Tensor vec64(const std::vector<double>& values, const nn::Shape& shape) { return Tensor::from_vector(values, shape); }

Tensor rand64(const nn::Shape& shape, uint64_t seed, double scale) {
  nn::Rng rng(seed);
  Tensor t = nn::randn(shape, rng, nn::DType::F64, scale);
  t.set_requires_grad(true);
  return t;
}

Tensor uniform64(const nn::Shape& shape, uint64_t seed, double lo, double hi) {
  nn::Rng rng(seed);
  Tensor t = nn::rand_uniform(shape, rng, lo, hi, nn::DType::F64);
  t.set_requires_grad(true);
  return t;
}

double max_rel_diff(const Tensor& a, const Tensor& b) {
  REQUIRE(a.shape() == b.shape());
  double worst = 0;
  for (int64_t i = 0; i < a.numel(); ++i) {
    const double x = a.get(i), y = b.get(i);
    worst = std::max(worst, std::abs(x - y) / std::max(1.0, std::abs(y)));
  }
  return worst;
}

GradCheckResult gradcheck(const std::string& name, const Fn& f, const std::vector<Tensor>& inputs,
                          const GradCheckOptions& opt) {
  GradCheckResult res;
  for (const Tensor& t : inputs)
    if (t.defined() && t.dtype() != nn::DType::F64) {
      res.ok = false;
      res.message = name + ": gradcheck inputs must be float64";
      return res;
    }
  // Analytic gradients.
  for (Tensor t : inputs)
    if (t.defined()) t.zero_grad();
  Tensor y = f(inputs);
  nn::Rng rng(opt.seed);
  const Tensor R = nn::randn(y.shape(), rng, nn::DType::F64);
  auto project = [&](const Tensor& out) {
    double s = 0;
    const double* p = out.data<double>();
    const double* r = R.data<double>();
    for (int64_t i = 0; i < out.numel(); ++i) s += p[i] * r[i];
    return s;
  };
  Tensor loss = nn::ops::sum(nn::ops::mul(y, R));
  nn::backward(loss);

  std::ostringstream msg;
  for (size_t k = 0; k < inputs.size(); ++k) {
    Tensor x = inputs[k];
    if (!x.defined() || !x.requires_grad()) continue;
    Tensor g = x.grad();
    double* px = x.data<double>();
    const int64_t n = x.numel();
    const int64_t stride = opt.max_checks_per_input > 0 && n > opt.max_checks_per_input
                               ? (n + opt.max_checks_per_input - 1) / opt.max_checks_per_input
                               : 1;
    for (int64_t i = (k * 7919) % stride; i < n; i += stride) {
      const double orig = px[i];
      double lp, lm;
      {
        nn::NoGrad ng;
        px[i] = orig + opt.eps;
        lp = project(f(inputs));
        px[i] = orig - opt.eps;
        lm = project(f(inputs));
        px[i] = orig;
      }
      const double num = (lp - lm) / (2 * opt.eps);
      const double ana = g.defined() ? g.get(i) : 0.0;
      if (!std::isfinite(ana) || std::abs(ana - num) > opt.atol + opt.rtol * std::abs(num)) {
        res.ok = false;
        msg << name << ": input " << k << " " << x.shape() << " element " << i
            << ": analytic " << ana << " vs numeric " << num << " (diff " << std::abs(ana - num)
            << ")";
        res.message = msg.str();
        return res;
      }
    }
  }
  res.message = name + ": ok";
  return res;
}

}  // namespace diva::test
