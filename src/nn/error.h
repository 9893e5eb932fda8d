#pragma once
// Errors: the library never exits. DIVA_CHECK throws diva::Error with the file, the line,
// the function and a message that should name the op and the shapes involved.
#include <sstream>
#include <stdexcept>
#include <string>

namespace diva {

class Error : public std::runtime_error {
 public:
  explicit Error(const std::string& what) : std::runtime_error(what) {}
};

namespace detail {
inline void append(std::ostringstream&) {}
template <class A, class... R>
void append(std::ostringstream& os, const A& a, const R&... r) {
  os << a;
  append(os, r...);
}
template <class... A>
[[noreturn]] void fail(const char* file, int line, const char* func, const char* cond,
                       const A&... msg) {
  std::ostringstream os;
  append(os, msg...);
  if (sizeof...(A) == 0) os << "check failed: " << cond;
  os << " [" << file << ":" << line << " in " << func << "]";
  throw Error(os.str());
}
}  // namespace detail

}  // namespace diva

// DIVA_CHECK(cond, "matmul: ", a.shape(), " vs ", b.shape())
#define DIVA_CHECK(cond, ...)                                                            \
  do {                                                                                   \
    if (!(cond)) ::diva::detail::fail(__FILE__, __LINE__, __func__, #cond, ##__VA_ARGS__); \
  } while (0)

#define DIVA_FAIL(...) ::diva::detail::fail(__FILE__, __LINE__, __func__, "", __VA_ARGS__)
