// The C program tests/runtime/c_api_test.c, called from here too so that test_runtime
// covers the C API with the same checks (its own executable is the ctest c_api_test).
#include <catch2/catch.hpp>

#include "runtime/runtime_fixtures.h"

extern "C" int diva_c_api_test_run(const char* checkpoint, const char* calib);

TEST_CASE("runtime: the C API, driven from C", "[runtime][c_api]") {
  const int failed = diva_c_api_test_run(diva::test::untrained_checkpoint().c_str(), diva::test::untrained_calib().c_str());
  CHECK(failed == 0);
}
