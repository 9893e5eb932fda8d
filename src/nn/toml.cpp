#include "nn/toml.h"

#include <cctype>
#include <cmath>
#include <cerrno>
#include <cstdlib>
#include <filesystem>
#include <fstream>
#include <sstream>

#include "nn/error.h"

namespace diva::nn {

namespace {

std::string trim(const std::string& s) {
  size_t a = 0, b = s.size();
  while (a < b && std::isspace(static_cast<unsigned char>(s[a]))) ++a;
  while (b > a && std::isspace(static_cast<unsigned char>(s[b - 1]))) --b;
  return s.substr(a, b - a);
}

bool valid_key(const std::string& k) {
  if (k.empty()) return false;
  for (char c : k)
    if (!(std::isalnum(static_cast<unsigned char>(c)) || c == '_' || c == '-' || c == '.')) return false;
  return k.front() != '.' && k.back() != '.' && k.find("..") == std::string::npos;
}

// Whether s[i] (a quote) is escaped: preceded by an odd number of backslashes ("a\\" ends
// with an escaped backslash, and its quote closes the string).
bool escaped(const std::string& s, size_t i) {
  size_t n = 0;
  while (n < i && s[i - 1 - n] == '\\') ++n;
  return n % 2 == 1;
}

// Strips a trailing comment that is not inside a string.
std::string strip_comment(const std::string& line) {
  bool in_str = false;
  for (size_t i = 0; i < line.size(); ++i) {
    if (line[i] == '"' && !escaped(line, i)) in_str = !in_str;
    if (line[i] == '#' && !in_str) return line.substr(0, i);
  }
  return line;
}

struct Parser {
  const std::string& src;
  int line;
  [[noreturn]] void fail(const std::string& msg) const {
    DIVA_FAIL(src, ":", line, ": ", msg);
  }
  Toml::Scalar scalar(const std::string& tok) const {
    if (tok.empty()) fail("missing value");
    if (tok.front() == '"') {
      if (tok.size() < 2 || tok.back() != '"') fail("unterminated string " + tok);
      std::string out;
      for (size_t i = 1; i + 1 < tok.size(); ++i) {
        // TOML's basic strings hold no control characters but tab (newlines are "\n").
        const unsigned char c = static_cast<unsigned char>(tok[i]);
        if ((c < 0x20 && c != '\t') || c == 0x7f) fail("control character " + std::to_string(int(c)) + " in a string");
        if (tok[i] == '"' && !escaped(tok, i)) fail("unescaped quote inside the string " + tok);
        if (tok[i] == '\\' && i + 2 < tok.size()) {
          const char e = tok[++i];
          out += e == 'n' ? '\n' : e == 't' ? '\t' : e;
        } else {
          out += tok[i];
        }
      }
      return out;
    }
    if (tok == "true") return true;
    if (tok == "false") return false;
    std::string t;
    for (char c : tok)
      if (c != '_') t += c;
    errno = 0;
    char* end = nullptr;
    const bool looks_float = t.find_first_of(".eE") != std::string::npos || t == "inf" || t == "nan";
    if (!looks_float) {
      const long long v = std::strtoll(t.c_str(), &end, 10);
      if (end && *end == '\0' && errno == 0 && !t.empty()) return int64_t(v);
    }
    const double d = std::strtod(t.c_str(), &end);
    if (end && *end == '\0' && errno == 0 && !t.empty()) return d;
    fail("cannot read value '" + tok + "' (expected a number, true/false, \"string\" or [array])");
  }
  Toml::Value value(const std::string& raw) const {
    Toml::Value v;
    v.line = line;
    const std::string s = trim(raw);
    if (!s.empty() && s.front() == '[') {
      if (s.back() != ']') fail("unterminated array (arrays must fit on one line)");
      v.is_array = true;
      const std::string body = s.substr(1, s.size() - 2);
      std::string cur;
      bool in_str = false;
      for (size_t i = 0; i <= body.size(); ++i) {
        if (i == body.size() || (body[i] == ',' && !in_str)) {
          const std::string tok = trim(cur);
          if (!tok.empty()) v.items.push_back(scalar(tok));
          else if (i != body.size()) fail("empty array element");
          cur.clear();
          continue;
        }
        if (body[i] == '"' && !escaped(body, i)) in_str = !in_str;
        cur += body[i];
      }
      return v;
    }
    v.items.push_back(scalar(s));
    return v;
  }
};

const char* type_of(const Toml::Scalar& s) {
  switch (s.index()) {
    case 0: return "integer";
    case 1: return "float";
    case 2: return "boolean";
    default: return "string";
  }
}

}  // namespace

Toml Toml::parse(const std::string& text, const std::string& source) {
  Toml t;
  t.source_ = source;
  std::istringstream in(text);
  std::string raw, table;
  int lineno = 0;
  while (std::getline(in, raw)) {
    ++lineno;
    Parser p{source, lineno};
    const std::string line = trim(strip_comment(raw));
    if (line.empty()) continue;
    if (line.front() == '[') {
      if (line.back() != ']' || line.size() < 3) p.fail("malformed table header '" + line + "'");
      table = trim(line.substr(1, line.size() - 2));
      if (!valid_key(table)) p.fail("invalid table name '" + table + "'");
      continue;
    }
    const size_t eq = line.find('=');
    if (eq == std::string::npos) p.fail("expected 'key = value', got '" + line + "'");
    const std::string key = trim(line.substr(0, eq));
    if (!valid_key(key)) p.fail("invalid key '" + key + "'");
    const std::string full = table.empty() ? key : table + "." + key;
    if (t.values_.count(full)) p.fail("key '" + full + "' defined twice (first on line " +
                                      std::to_string(t.values_[full].line) + ")");
    t.values_[full] = p.value(line.substr(eq + 1));
    t.values_[full].file = source;
  }
  return t;
}

Toml Toml::load(const std::string& path) { return load(path, 0); }

Toml Toml::load(const std::string& path, int depth) {
  std::ifstream f(path);
  DIVA_CHECK(f.good(), path, ": cannot open config file");
  std::stringstream ss;
  ss << f.rdbuf();
  Toml t = parse(ss.str(), path);
  auto it = t.values_.find("base");
  if (it == t.values_.end()) return t;
  // `base = "file.toml"` (relative to this file): start from that config, then apply ours.
  DIVA_CHECK(depth < 8, path, ": 'base' chain is deeper than 8 files (a cycle?)");
  const Value& v = it->second;
  DIVA_CHECK(!v.is_array && std::holds_alternative<std::string>(v.items[0]), path, ": line ", v.line,
             ": 'base' must be a \"string\" naming the config this one extends");
  const std::string base_path =
      (std::filesystem::path(path).parent_path() / std::get<std::string>(v.items[0])).lexically_normal().string();
  Toml merged = load(base_path, depth + 1);
  t.values_.erase(it);
  for (auto& [k, val] : t.values_) merged.values_[k] = val;
  merged.source_ = path + " (base " + base_path + ")";
  return merged;
}

void Toml::set_from_string(const std::string& assignment) {
  const size_t eq = assignment.find('=');
  DIVA_CHECK(eq != std::string::npos, "override '", assignment, "': expected key=value");
  const std::string key = trim(assignment.substr(0, eq));
  DIVA_CHECK(valid_key(key), "override '", assignment, "': invalid key '", key, "'");
  Parser p{"override " + key, 0};
  values_[key] = p.value(assignment.substr(eq + 1));
}

const Toml::Value* Toml::find(const std::string& key, const char*) const {
  auto it = values_.find(key);
  if (it == values_.end()) return nullptr;
  used_.insert(key);
  return &it->second;
}

std::string Toml::location(const Value& v) const {
  if (v.line == 0) return "command-line override";  // set_from_string
  return (v.file.empty() ? source_ : v.file) + ":" + std::to_string(v.line);
}

std::string Toml::where(const std::string& key) const {
  auto it = values_.find(key);
  return it == values_.end() ? source_ : location(it->second);
}

void Toml::type_error(const std::string& key, const Value& v, const char* type) const {
  DIVA_FAIL(location(v), ": key '", key, "' must be ", type, ", got ", v.is_array ? "an array" : type_of(v.items.at(0)));
}

int64_t Toml::get_int(const std::string& key, int64_t def) const {
  const Value* v = find(key, "integer");
  if (!v) return def;
  if (v->is_array || v->items[0].index() != 0) type_error(key, *v, "an integer");
  return std::get<int64_t>(v->items[0]);
}

double Toml::get_double(const std::string& key, double def) const {
  const Value* v = find(key, "number");
  if (!v) return def;
  if (v->is_array) type_error(key, *v, "a number");
  if (v->items[0].index() == 0) return double(std::get<int64_t>(v->items[0]));
  if (v->items[0].index() != 1) type_error(key, *v, "a number");
  // inf and nan are TOML floats, but no setting means them (an infinite data.gen_hours
  // would generate forever): refused here, for every key.
  const double d = std::get<double>(v->items[0]);
  if (!std::isfinite(d))
    DIVA_FAIL(location(*v), ": key '", key, "' must be a finite number, got ", d);
  return d;
}

bool Toml::get_bool(const std::string& key, bool def) const {
  const Value* v = find(key, "boolean");
  if (!v) return def;
  if (v->is_array || v->items[0].index() != 2) type_error(key, *v, "true or false");
  return std::get<bool>(v->items[0]);
}

std::string Toml::get_string(const std::string& key, const std::string& def) const {
  const Value* v = find(key, "string");
  if (!v) return def;
  if (v->is_array || v->items[0].index() != 3) type_error(key, *v, "a \"string\"");
  return std::get<std::string>(v->items[0]);
}

std::vector<std::string> Toml::get_strings(const std::string& key, const std::vector<std::string>& def) const {
  const Value* v = find(key, "array of strings");
  if (!v) return def;
  if (!v->is_array) type_error(key, *v, "an array of strings");
  std::vector<std::string> out;
  for (const Scalar& s : v->items) {
    if (s.index() != 3) type_error(key, *v, "an array of strings");
    out.push_back(std::get<std::string>(s));
  }
  return out;
}

void Toml::check_all_used() const {
  std::string unknown;
  for (const auto& [k, v] : values_)
    if (!used_.count(k))
      unknown += "\n  unknown key '" + k + "' (" +
                 (v.line == 0 ? "command-line override"
                              : (v.file.empty() || v.file == source_ ? "" : v.file + ", ") + "line " + std::to_string(v.line)) +
                 ")";
  DIVA_CHECK(unknown.empty(), source_, ": config has keys this build does not know:", unknown,
             "\n  (see docs/CONFIG.md for the keys and their meaning)");
}

std::vector<std::string> Toml::keys() const {
  std::vector<std::string> k;
  for (const auto& [key, v] : values_) k.push_back(key);
  return k;
}

}  // namespace diva::nn
