// The TOML reader (nn/toml.h): values, and errors that name the file and the line.
#include <catch2/catch.hpp>

#include <string>
#include <vector>

#include "nn/toml.h"
#include "support/helpers.h"

using diva::nn::Toml;
using diva::test::error_of;

TEST_CASE("toml: tables, scalars, arrays, comments", "[config]") {
  Toml t = Toml::parse(R"(
name = "quick"   # trailing comment
[model]
dim = 64
dropout = 0.1
norm_first = true
[data.sub]
names = ["a", "b # not a comment"]
big = 1_000
)", "test.toml");
  CHECK(t.get_string("name", "") == "quick");
  CHECK(t.get_int("model.dim", 0) == 64);
  CHECK(t.get_double("model.dropout", 0) == 0.1);
  CHECK(t.get_double("model.dim", 0) == 64.0);
  CHECK(t.get_bool("model.norm_first", false));
  CHECK(t.get_strings("data.sub.names", {}) == std::vector<std::string>{"a", "b # not a comment"});
  CHECK(t.get_int("data.sub.big", 0) == 1000);
  CHECK(t.get_int("missing", 7) == 7);
  t.check_all_used();
}

TEST_CASE("toml: malformed input names file and line", "[config]") {
  CHECK(error_of([] { Toml::parse("a = 1\nb 2\n", "x.toml"); }).find("x.toml:2: expected 'key = value'") != std::string::npos);
  CHECK(error_of([] { Toml::parse("[model\n", "x.toml"); }).find("x.toml:1: malformed table header") != std::string::npos);
  CHECK(error_of([] { Toml::parse("a = \"open\n", "x.toml"); }).find("unterminated string") != std::string::npos);
  CHECK(error_of([] { Toml::parse("a = 1\na = 2\n", "x.toml"); }).find("defined twice") != std::string::npos);
  CHECK(error_of([] { Toml::parse("a = 1x\n", "x.toml"); }).find("cannot read value '1x'") != std::string::npos);
  Toml t = Toml::parse("[train]\nsteps = \"ten\"\n", "x.toml");
  CHECK(error_of([&] { t.get_int("train.steps", 0); }).find("x.toml:2: key 'train.steps' must be an integer, got string") !=
        std::string::npos);
}
