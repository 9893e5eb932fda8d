#include "nn/config_key.h"

#include <cstdio>
#include <cstdlib>

namespace diva::nn {

namespace {

constexpr int64_t kIntMax = std::numeric_limits<int>::max();
constexpr int64_t kI64Max = std::numeric_limits<int64_t>::max();

// Bounds as errors and the doc print them: 2^20 rather than 1048576, 2^31 - 1 for the
// largest int.
std::string int_text(int64_t v) {
  if (v == kIntMax) return "2^31 - 1";
  if (v >= (int64_t(1) << 20) && (v & (v - 1)) == 0) {
    int k = 0;
    while ((int64_t(1) << k) != v) ++k;
    return "2^" + std::to_string(k);
  }
  return std::to_string(v);
}

}  // namespace

std::string KeySpec::section() const {
  const size_t dot = name.find('.');
  return dot == std::string::npos ? "" : name.substr(0, dot);
}

std::string KeySpec::leaf() const {
  const size_t dot = name.find('.');
  return dot == std::string::npos ? name : name.substr(dot + 1);
}

const char* KeySpec::type_name() const {
  switch (type) {
    case Type::Integer: return "integer";
    case Type::Number: return "number";
    case Type::Boolean: return "boolean";
    case Type::String: return "string";
  }
  return "?";
}

std::string KeySpec::range() const {
  switch (type) {
    case Type::Integer:
      if (int_lo == int_hi) return int_text(int_lo);
      if (int_hi == kI64Max) return int_lo == 1 ? "positive" : ">= " + int_text(int_lo);
      return "in [" + int_text(int_lo) + ", " + int_text(int_hi) + "]";
    case Type::Number: {
      const bool lo = std::isfinite(num_lo), hi = std::isfinite(num_hi);
      if (lo && hi)
        return std::string("in ") + (lo_open ? "(" : "[") + number_text(num_lo) + ", " + number_text(num_hi) +
               (hi_open ? ")" : "]");
      if (lo && lo_open) return num_lo == 0 ? "positive" : "> " + number_text(num_lo);
      if (lo) return ">= " + number_text(num_lo);
      if (hi) return (hi_open ? "< " : "<= ") + number_text(num_hi);
      return "finite";
    }
    case Type::Boolean: return "";
    case Type::String: {
      std::string s;
      for (size_t i = 0; i < names.size(); ++i)
        s += (i == 0 ? "" : i + 1 == names.size() ? " or " : ", ") + toml_string(names[i]);
      return s;
    }
  }
  return "";
}

std::string KeySpec::allowed() const {
  const std::string r = range();
  if (rule.empty()) return r;
  return r.empty() ? rule : r + "; " + rule;
}

void refuse_key(const Toml& t, const std::string& key, const std::string& allowed, const std::string& got) {
  DIVA_FAIL(t.where(key), ": key '", key, "' must be ", allowed, ", got ", got);
}

std::string number_text(double v) {
  char b[40];
  int p = 1;
  for (; p < 17; ++p) {
    std::snprintf(b, sizeof b, "%.*g", p, v);
    if (std::strtod(b, nullptr) == v) break;
  }
  // %g writes 60 with one digit as 6e+01: where the decimal exponent is in [-4, 17), as
  // many digits as reach the units give the plain form ("60", "180", "0.0001").
  if (std::isfinite(v) && v != 0) {
    const int e = int(std::floor(std::log10(std::abs(v))));
    if (e >= -4 && e < 17) p = std::max(p, e + 1);
  }
  std::snprintf(b, sizeof b, "%.*g", p, v);
  return b;
}

std::string toml_string(const std::string& v) {
  std::string out = "\"";
  for (char c : v) {
    if (c == '\\' || c == '"') out += '\\', out += c;
    else if (c == '\n') out += "\\n";
    else if (c == '\t') out += "\\t";
    else out += c;
  }
  return out + "\"";
}

}  // namespace diva::nn
