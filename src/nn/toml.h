#pragma once
// A strict reader for the TOML subset our configs use: [table] and [table.sub] headers,
// `key = value` with integers, floats, booleans, basic "strings" and one-line arrays of
// those, and # comments. Anything else is an error that names the file and the line.
//
// Consumers read values with the typed getters and finally call check_all_used(), which
// names every key nobody read: a misspelt key never passes silently.
#include <cstdint>
#include <map>
#include <set>
#include <string>
#include <variant>
#include <vector>

namespace diva::nn {

class Toml {
 public:
  using Scalar = std::variant<int64_t, double, bool, std::string>;
  struct Value {
    std::vector<Scalar> items;  // one item for a scalar
    bool is_array = false;
    int line = 0;
    std::string file;  // the file the value came from (a config may extend a base)
  };

  static Toml parse(const std::string& text, const std::string& source);
  // A file may start from another: `base = "other.toml"` (a path relative to the file)
  // loads that config first and then applies this file's keys over it.
  static Toml load(const std::string& path);

  bool has(const std::string& key) const { return values_.count(key) > 0; }  // "train.steps"
  // Typed reads; the default is returned when the key is absent. A present key of the
  // wrong type is an error naming the key, its line and the expected type.
  int64_t get_int(const std::string& key, int64_t def) const;
  double get_double(const std::string& key, double def) const;  // integers are accepted
  bool get_bool(const std::string& key, bool def) const;
  std::string get_string(const std::string& key, const std::string& def) const;
  std::vector<std::string> get_strings(const std::string& key, const std::vector<std::string>& def) const;

  // Throws listing every key that was never read (e.g. "train.stpes"), with its line.
  void check_all_used() const;
  const std::string& source() const { return source_; }
  // Where a key's value came from, for messages: "file:line", "command-line override" for
  // set_from_string, and source() for an absent key.
  std::string where(const std::string& key) const;
  std::vector<std::string> keys() const;

  // Overrides from the command line: "train.steps=100" (value in TOML syntax).
  void set_from_string(const std::string& assignment);

 private:
  static Toml load(const std::string& path, int depth);
  const Value* find(const std::string& key, const char* type) const;
  [[noreturn]] void type_error(const std::string& key, const Value& v, const char* type) const;
  std::string location(const Value& v) const;
  std::string source_;
  std::map<std::string, Value> values_;
  mutable std::set<std::string> used_;
};

}  // namespace diva::nn
