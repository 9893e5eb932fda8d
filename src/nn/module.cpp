#include "nn/module.h"

#include <cmath>
#include <cstdio>

namespace diva::nn {

void Module::check_name(const std::string& name) const {
  DIVA_CHECK(!name.empty() && name.find('.') == std::string::npos && name.find('/') == std::string::npos,
             type_name_, ": invalid member name '", name, "' (non-empty, no '.' or '/')");
  for (const auto& p : params_) DIVA_CHECK(p.first != name, type_name_, ": name '", name, "' registered twice");
  for (const auto& p : buffers_) DIVA_CHECK(p.first != name, type_name_, ": name '", name, "' registered twice");
  for (const auto& c : children_) DIVA_CHECK(c.first != name, type_name_, ": name '", name, "' registered twice");
}

Tensor& Module::register_parameter(const std::string& name, Tensor t) {
  check_name(name);
  DIVA_CHECK(t.defined(), type_name_, ": parameter '", name, "' is undefined");
  t.set_requires_grad(true);
  params_.emplace_back(name, t);
  return params_.back().second;
}

Tensor& Module::register_buffer(const std::string& name, Tensor t) {
  check_name(name);
  DIVA_CHECK(t.defined(), type_name_, ": buffer '", name, "' is undefined");
  buffers_.emplace_back(name, t);
  return buffers_.back().second;
}

NamedTensors Module::named_parameters(const std::string& prefix) const {
  NamedTensors out;
  for (const auto& [n, t] : params_) out.emplace_back(prefix + n, t);
  for (const auto& [n, c] : children_) {
    NamedTensors sub = c->named_parameters(prefix + n + ".");
    out.insert(out.end(), sub.begin(), sub.end());
  }
  return out;
}

NamedTensors Module::named_buffers(const std::string& prefix) const {
  NamedTensors out;
  for (const auto& [n, t] : buffers_) out.emplace_back(prefix + n, t);
  for (const auto& [n, c] : children_) {
    NamedTensors sub = c->named_buffers(prefix + n + ".");
    out.insert(out.end(), sub.begin(), sub.end());
  }
  return out;
}

NamedTensors Module::state(const std::string& prefix) const {
  NamedTensors out = named_parameters(prefix);
  NamedTensors b = named_buffers(prefix);
  out.insert(out.end(), b.begin(), b.end());
  return out;
}

std::vector<std::pair<std::string, Module*>> Module::named_children() const {
  std::vector<std::pair<std::string, Module*>> out;
  for (const auto& [n, c] : children_) out.emplace_back(n, c.get());
  return out;
}

std::vector<Tensor> Module::parameters() const {
  std::vector<Tensor> out;
  for (auto& [n, t] : named_parameters()) out.push_back(t);
  return out;
}

int64_t Module::num_parameters() const {
  int64_t n = 0;
  for (auto& [name, t] : named_parameters()) n += t.numel();
  return n;
}

void Module::train(bool on) {
  training_ = on;
  on_train(on);
  for (auto& [n, c] : children_) c->train(on);
}

void Module::to(DType d) {
  for (auto& [n, t] : params_) t.convert_(d);
  for (auto& [n, t] : buffers_) t.convert_(d);
  for (auto& [n, c] : children_) c->to(d);
}

DType Module::dtype() const {
  NamedTensors p = named_parameters();
  return p.empty() ? DType::F32 : p.front().second.dtype();
}

void Module::zero_grad() {
  for (auto& [n, t] : params_) t.zero_grad();
  for (auto& [n, c] : children_) c->zero_grad();
}

namespace {
std::string with_commas(int64_t v) {
  std::string s = std::to_string(v);
  for (int i = int(s.size()) - 3; i > 0; i -= 3) s.insert(size_t(i), ",");
  return s;
}
}  // namespace

void Module::summary_into(std::string& out, const std::string& prefix, int depth) const {
  for (const auto& [n, c] : children_) {
    out += prefix + n + " (" + c->type_name() + "): " + with_commas(c->num_parameters()) + "\n";
    if (depth > 1) c->summary_into(out, prefix + "  ", depth - 1);
  }
}

std::string Module::summary(int depth) const {
  std::string out = type_name_ + ": " + with_commas(num_parameters()) + " parameters\n";
  summary_into(out, "  ", depth);
  return out;
}

std::string name_to_path(const std::string& dotted) {
  std::string s = dotted;
  for (char& c : s)
    if (c == '.') c = '/';
  return s;
}

std::string path_to_name(const std::string& path) {
  std::string s = path;
  for (char& c : s)
    if (c == '/') c = '.';
  return s;
}

Tensor init_uniform_fan_in(const Shape& shape, int64_t fan_in, Rng& rng) {
  DIVA_CHECK(fan_in > 0, "init_uniform_fan_in: fan_in must be positive");
  const double b = 1.0 / std::sqrt(double(fan_in));
  return rand_uniform(shape, rng, -b, b);
}

Tensor init_xavier_uniform(const Shape& shape, int64_t fan_in, int64_t fan_out, Rng& rng) {
  const double a = std::sqrt(6.0 / double(fan_in + fan_out));
  return rand_uniform(shape, rng, -a, a);
}

}  // namespace diva::nn
