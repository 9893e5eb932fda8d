#pragma once
// Config keys as tables (issue 17): each key has its name, its TOML type, its allowed
// values, its meaning and its binding to a field of a config struct C; reading, writing,
// validation and the docs all walk a table of them, so a key is added, bounded and
// documented in one place. The model's keys bind model::ModelConfig (model/model_config.h);
// the trainer's table binds train::TrainConfig and lifts the model's keys through its
// `model` member (ConfigKey<TrainConfig>::lift), so each key is still defined once.
//
// A field is reached by a generic getter, the same for a mutable config (reading) and a
// const one (writing, checking): [](auto& c) -> auto& { return c.net.dim; }.
#include <algorithm>
#include <cmath>
#include <cstdint>
#include <functional>
#include <limits>
#include <string>
#include <type_traits>
#include <utility>
#include <vector>

#include "nn/error.h"
#include "nn/toml.h"

namespace diva::nn {

// What a key is, apart from the config it binds.
struct KeySpec {
  enum class Type { Integer, Number, Boolean, String };

  std::string name;  // "model.dim"; a top-level key has no table ("name")
  Type type = Type::Integer;
  // Integer: allowed values [int_lo, int_hi]. Number: between num_lo and num_hi (each bound
  // included unless open; infinite: none); every number must be finite.
  int64_t int_lo = std::numeric_limits<int64_t>::min(), int_hi = std::numeric_limits<int64_t>::max();
  double num_lo = -std::numeric_limits<double>::infinity(), num_hi = std::numeric_limits<double>::infinity();
  bool lo_open = false, hi_open = false;
  std::vector<std::string> names;  // String: the values it may take (empty: any string)
  // A further condition, often on other keys, as it reads after "must be ...; "
  // ("a multiple of model.heads"); empty: none.
  std::string rule;
  std::string doc;      // the meaning, one Markdown paragraph
  bool legacy = false;  // an older key: still read from older configs and checkpoints, never written

  std::string section() const;  // "model"; "" for a top-level key
  std::string leaf() const;     // "dim": the name within its section
  const char* type_name() const;  // "integer", "number", "boolean", "string"
  // The allowed values without the rule: "in [1, 1024]", "positive", "\"adam\" or \"adamw\"";
  // empty: any value of the type.
  std::string range() const;
  // What the value must be, as errors and docs/CONFIG.md say it: range(), with the rule
  // after "; "; empty: any value of the type.
  std::string allowed() const;
};

// v as the shortest decimal that reads back as the same double ("0.1", "1e-05", "60").
std::string number_text(double v);
// v as a TOML basic string, quoted, with backslash, quote, newline and tab escaped.
std::string toml_string(const std::string& v);
// The error of a key whose value is not allowed: "<file>:<line>: key 'k' must be <allowed>, got <got>".
[[noreturn]] void refuse_key(const Toml& t, const std::string& key, const std::string& allowed, const std::string& got);

// The allowed interval of a number key.
struct Range {
  double lo = -std::numeric_limits<double>::infinity(), hi = std::numeric_limits<double>::infinity();
  bool lo_open = false, hi_open = false;
  bool holds(double v) const {
    return std::isfinite(v) && (lo_open ? v > lo : v >= lo) && (hi_open ? v < hi : v <= hi);
  }
  static Range closed(double lo, double hi) { return {lo, hi, false, false}; }
  static Range at_least(double lo) { return {lo, std::numeric_limits<double>::infinity(), false, false}; }
  static Range positive() { return {0, std::numeric_limits<double>::infinity(), true, false}; }
  static Range unit_open() { return {0, 1, false, true}; }  // [0, 1): a dropout probability
  static Range finite() { return {}; }
};

// A key bound to a field of C. The makers below build the usual kinds.
template <class C>
struct ConfigKey : KeySpec {
  // Reads the key from t into c when t has it. A wrong type or a value outside the range
  // or the names is an error naming t's file and line, the key, what was expected and
  // what was given.
  std::function<void(const Toml& t, C& c)> read;
  // c's value as TOML text ("256", "0.1", "\"adam\"", "true"); reads back exactly.
  std::function<std::string(const C& c)> write;
  // Whether c's value is allowed: in the range or the names, finite, and the rule holds.
  std::function<bool(const C& c)> ok;

  // An integer in [lo, hi]; the field may be narrower than int64 (hi must fit it).
  template <class Get>
  static ConfigKey integer(const char* name, Get get, int64_t lo, int64_t hi, const char* doc) {
    ConfigKey k = start(name, Type::Integer, doc);
    k.int_lo = lo, k.int_hi = hi;
    const std::string key = k.name, range = k.range();
    k.read = [=](const Toml& t, C& c) {
      if (!t.has(key)) return;
      const int64_t v = t.get_int(key, 0);
      if (v < lo || v > hi) refuse_key(t, key, range, std::to_string(v));
      auto& f = get(c);
      f = std::remove_reference_t<decltype(f)>(v);
    };
    k.write = [=](const C& c) { return std::to_string(get(c)); };
    k.ok = [=](const C& c) { return int_in(get(c), lo, hi); };
    return k;
  }

  template <class Get>
  static ConfigKey number(const char* name, Get get, Range r, const char* doc) {
    ConfigKey k = start(name, Type::Number, doc);
    k.num_lo = r.lo, k.num_hi = r.hi, k.lo_open = r.lo_open, k.hi_open = r.hi_open;
    const std::string key = k.name, range = k.range();
    k.read = [=](const Toml& t, C& c) {
      if (!t.has(key)) return;
      const double v = t.get_double(key, 0);  // finite, or an error
      if (!r.holds(v)) refuse_key(t, key, range, number_text(v));
      get(c) = v;
    };
    k.write = [=](const C& c) { return number_text(get(c)); };
    k.ok = [=](const C& c) { return r.holds(get(c)); };
    return k;
  }

  template <class Get>
  static ConfigKey flag(const char* name, Get get, const char* doc) {
    ConfigKey k = start(name, Type::Boolean, doc);
    const std::string key = k.name;
    k.read = [=](const Toml& t, C& c) {
      if (t.has(key)) get(c) = t.get_bool(key, false);
    };
    k.write = [=](const C& c) { return std::string(get(c) ? "true" : "false"); };
    k.ok = [](const C&) { return true; };
    return k;
  }

  // A string; with names, one of them.
  template <class Get>
  static ConfigKey text(const char* name, Get get, std::vector<std::string> names, const char* doc) {
    ConfigKey k = start(name, Type::String, doc);
    k.names = std::move(names);
    const std::string key = k.name, range = k.range();
    const std::vector<std::string> allowed = k.names;
    auto fits = [allowed](const std::string& s) {
      return allowed.empty() || std::find(allowed.begin(), allowed.end(), s) != allowed.end();
    };
    k.read = [=](const Toml& t, C& c) {
      if (!t.has(key)) return;
      const std::string s = t.get_string(key, "");
      if (!fits(s)) refuse_key(t, key, range, toml_string(s));
      get(c) = s;
    };
    k.write = [=](const C& c) { return toml_string(get(c)); };
    k.ok = [=](const C& c) { return fits(get(c)); };
    return k;
  }

  // An enum named by a string: the library's parser reads it, its name function writes it;
  // `values` are the ones it may take, in the order the doc lists them.
  template <class E, class Get, class Name, class Parse>
  static ConfigKey named(const char* name, Get get, std::vector<E> values, Name to_name, Parse parse, const char* doc) {
    ConfigKey k = start(name, Type::String, doc);
    for (E v : values) k.names.push_back(to_name(v));
    const std::string key = k.name, range = k.range();
    k.read = [=](const Toml& t, C& c) {
      if (!t.has(key)) return;
      const std::string s = t.get_string(key, "");
      E v{};
      try {
        v = parse(s);
      } catch (const Error&) {
        refuse_key(t, key, range, toml_string(s));
      }
      get(c) = v;
    };
    k.write = [=](const C& c) { return toml_string(to_name(get(c))); };
    k.ok = [=](const C& c) { return std::find(values.begin(), values.end(), get(c)) != values.end(); };
    return k;
  }

  // A key of an inner config (C's member that `get` reaches), bound through it: the same
  // name, type, range, rule and doc, read into and written from that member.
  template <class Inner, class Get>
  static ConfigKey lift(const ConfigKey<Inner>& inner, Get get) {
    ConfigKey k;
    static_cast<KeySpec&>(k) = inner;
    k.read = [r = inner.read, get](const Toml& t, C& c) { r(t, get(c)); };
    k.write = [w = inner.write, get](const C& c) { return w(get(c)); };
    k.ok = [o = inner.ok, get](const C& c) { return o(get(c)); };
    return k;
  }

  // A key with its name, type and doc, bound to nothing yet: the caller sets read, write
  // and ok (a key the makers above do not cover, such as a legacy key).
  static ConfigKey start(const char* name, Type type, const char* doc) {
    ConfigKey k;
    k.name = name;
    k.type = type;
    k.doc = doc;
    return k;
  }

 private:
  template <class T>
  static bool int_in(T v, int64_t lo, int64_t hi) {
    if constexpr (std::is_unsigned_v<T>)
      return (lo <= 0 || v >= uint64_t(lo)) && hi >= 0 && v <= uint64_t(hi);
    else
      return int64_t(v) >= lo && int64_t(v) <= hi;
  }
};

// k, also bound by a rule that reads after "must be ...; " (holds: bool(const C&)).
template <class C, class Holds>
ConfigKey<C> with_rule(ConfigKey<C> k, const char* rule, Holds holds) {
  k.rule = rule;
  k.ok = [ok = k.ok, holds](const C& c) { return ok(c) && holds(c); };
  return k;
}

// Reads every key of `keys` from t into c (each key's own range checked as it is read),
// then checks each key's rule, which may involve other keys; the first one that does not
// hold is an error naming where the key is set, the key, what it must be and what it is.
// Keys t has that are not in `keys` are left alone (the caller's check_all_used names them).
template <class C>
void read_keys(const std::vector<ConfigKey<C>>& keys, const Toml& t, C& c) {
  for (const ConfigKey<C>& k : keys) k.read(t, c);
  for (const ConfigKey<C>& k : keys)
    if (!k.ok(c)) refuse_key(t, k.name, k.allowed(), k.write(c));
}

}  // namespace diva::nn
