// Which kernel table runs: detection of what the CPU and its OS support, DIVA_KERNELS,
// and the table in use (kernels.h).
#include <atomic>
#include <cstdlib>
#include <mutex>
#include <string>

#include "nn/error.h"
#include "nn/kernels/kernels.h"

#if defined(__aarch64__) && defined(__linux__)
#include <sys/auxv.h>
#ifndef HWCAP_ASIMD
#define HWCAP_ASIMD (1 << 1)
#endif
#endif

namespace diva::nn::kernels {

// Defined by the ISA translation units; null where the ISA is not this architecture's.
const Kernels* avx512_kernels();
const Kernels* avx2_kernels();
const Kernels* neon_kernels();
const Kernels* scalar_kernels();

namespace {

bool runnable(Isa isa) {
  switch (isa) {
    case Isa::Scalar:
      return true;
    case Isa::Avx2:
#if defined(__x86_64__)
      // GCC's and clang's checks include the OS's support of the register state (XCR0).
      return __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
#else
      return false;
#endif
    case Isa::Avx512:
#if defined(__x86_64__)
      return __builtin_cpu_supports("avx512f") && __builtin_cpu_supports("avx512vl") &&
             __builtin_cpu_supports("avx512bw") && __builtin_cpu_supports("avx512dq") &&
             __builtin_cpu_supports("avx2") && __builtin_cpu_supports("fma");
#else
      return false;
#endif
    case Isa::Neon:
#if defined(__aarch64__) && defined(__linux__)
      return (getauxval(AT_HWCAP) & HWCAP_ASIMD) != 0;
#elif defined(__aarch64__)
      return true;
#else
      return false;
#endif
  }
  return false;
}

std::string names(const std::vector<const Kernels*>& ks) {
  std::string s;
  for (const Kernels* k : ks) s += (s.empty() ? "" : ", ") + std::string(k->name);
  return s;
}

struct Choice {
  const Kernels* table = nullptr;
  std::string how;  // "chosen from the CPU" / "forced by DIVA_KERNELS=..."
};

Choice choose() {
  Choice c;
  const std::vector<const Kernels*> av = available();
  const char* env = std::getenv("DIVA_KERNELS");
  if (env && *env && std::string(env) != "auto") {
    const std::string want = env;
    for (const Kernels* k : compiled())
      if (want == k->name) {
        DIVA_CHECK(runnable(k->isa), "DIVA_KERNELS=", want, ": this CPU cannot run the ", want,
                   " kernels; it can run: ", names(av));
        c.table = k;
        c.how = "forced by DIVA_KERNELS=" + want;
        return c;
      }
    DIVA_CHECK(false, "DIVA_KERNELS=", want, ": no such kernels; this build has ", names(compiled()),
               " (or auto), and this CPU can run ", names(av));
  }
  c.table = av.front();
  c.how = "chosen from the CPU";
  return c;
}

std::mutex g_mu;
Choice* g_choice = nullptr;          // made once, under g_mu
std::atomic<const Kernels*> g_active{nullptr};

}  // namespace

std::vector<const Kernels*> compiled() {
  std::vector<const Kernels*> out;
  for (const Kernels* k : {avx512_kernels(), avx2_kernels(), neon_kernels(), scalar_kernels()})
    if (k) out.push_back(k);
  return out;
}

std::vector<const Kernels*> available() {
  std::vector<const Kernels*> out;
  for (const Kernels* k : compiled())
    if (runnable(k->isa)) out.push_back(k);
  return out;
}

const Kernels* find(const std::string& name) {
  for (const Kernels* k : available())
    if (name == k->name) return k;
  return nullptr;
}

const Kernels& scalar() { return *scalar_kernels(); }

const Kernels& active() {
  if (const Kernels* k = g_active.load(std::memory_order_acquire)) return *k;
  std::lock_guard<std::mutex> lk(g_mu);
  if (!g_choice) {
    Choice c = choose();  // throws on a bad DIVA_KERNELS, and again on the next call
    g_choice = new Choice(c);
    g_active.store(c.table, std::memory_order_release);
  }
  return *g_active.load(std::memory_order_acquire);
}

void set_active(const Kernels& k) {
  DIVA_CHECK(runnable(k.isa), "kernels: this CPU cannot run the ", k.name, " kernels");
  active();  // settle the first choice (and its message) before replacing it
  g_active.store(&k, std::memory_order_release);
}

std::string info() {
  const Kernels& k = active();
  std::string s = std::string(k.name) + " (" + k.describe + "), ";
  {
    std::lock_guard<std::mutex> lk(g_mu);
    s += g_choice && g_choice->table == &k ? g_choice->how : "set by the program";
  }
  s += "; this CPU runs " + names(available());
  return s;
}

}  // namespace diva::nn::kernels
