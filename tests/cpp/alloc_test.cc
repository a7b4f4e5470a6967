// The per-sample path allocates nothing: malloc, calloc, realloc and
// operator new are counted (Eigen allocates with malloc), over the whole
// Calibrator path — the attitude filter, the EKF's start-up window, the
// recursive updates, the change detector and a re-opening after a magnet
// is attached. Counting replaces glibc's malloc by interposition and calls
// the real one (__libc_malloc); not under AddressSanitizer, which owns malloc.
#include <atomic>
#include <cstddef>
#include <cstdlib>
#include <new>

#include <gtest/gtest.h>

#include "ironcal/calibrator.h"
#include "ironcal/simulator.h"

#if defined(__SANITIZE_ADDRESS__)
#define IRONCAL_COUNT_MALLOC 0
#elif defined(__has_feature)
#if __has_feature(address_sanitizer)
#define IRONCAL_COUNT_MALLOC 0
#endif
#endif
#ifndef IRONCAL_COUNT_MALLOC
#define IRONCAL_COUNT_MALLOC 1
#endif

namespace {
std::atomic<long> g_allocations{0};
std::atomic<bool> g_counting{false};
}  // namespace

#if IRONCAL_COUNT_MALLOC
extern "C" {
void* __libc_malloc(std::size_t);
void* __libc_calloc(std::size_t, std::size_t);
void* __libc_realloc(void*, std::size_t);
void* malloc(std::size_t n) {
  if (g_counting.load(std::memory_order_relaxed)) ++g_allocations;
  return __libc_malloc(n);
}
void* calloc(std::size_t n, std::size_t m) {
  if (g_counting.load(std::memory_order_relaxed)) ++g_allocations;
  return __libc_calloc(n, m);
}
void* realloc(void* p, std::size_t n) {
  if (g_counting.load(std::memory_order_relaxed)) ++g_allocations;
  return __libc_realloc(p, n);
}
}
#endif

namespace ironcal {
namespace {

// Allocations made by f() (operator new goes through malloc in libstdc++).
template <typename F>
long allocations_in(F&& f) {
  const long before = g_allocations.load();
  g_counting = true;
  f();
  g_counting = false;
  return g_allocations.load() - before;
}

TEST(Allocation, TheCountingHookSeesEigenAndNew) {
  if (!IRONCAL_COUNT_MALLOC) GTEST_SKIP() << "malloc belongs to the sanitizer here";
  // The hook must see what it is meant to catch, or the tests below prove nothing.
  EXPECT_GT(allocations_in([] {
              Eigen::MatrixXd m(20, 20);
              m.setZero();
              volatile double x = m(3, 3);
              (void)x;
            }),
            0);
  EXPECT_GT(allocations_in([] {
              int* volatile p = new int(1);  // volatile: not elided
              delete p;
            }),
            0);
}

TEST(Allocation, WholeCalibratorPathIncludingStartUpWindowAndReopening) {
  if (!IRONCAL_COUNT_MALLOC) GTEST_SKIP() << "malloc belongs to the sanitizer here";
  SimConfig c;
  c.duration = 120.0;
  c.attach_time = 60.0;  // V jumps from 0: the change detector re-opens the estimate
  const SimLog s = simulate(c);
  Calibrator cal;
  std::uint64_t reopened = 0;
  std::size_t j = 0;
  const long n = allocations_in([&] {
    for (std::size_t k = 0; k < s.t_imu.size(); ++k) {
      cal.update_imu(s.t_imu[k], s.gyr[k], s.acc[k]);
      for (; j < s.t_mag.size() && s.t_mag[j] <= s.t_imu[k]; ++j) {
        cal.update_mag(s.t_mag[j], s.mag[j]);
        (void)cal.ekf().calibrate(s.mag[j]);
      }
    }
    reopened = cal.changes(ChangeEvent::Kind::kReopened);
  });
  EXPECT_EQ(n, 0);
  EXPECT_GE(reopened, 1u);  // the path under test did include a re-opening
  EXPECT_GT(cal.mag_stats().used(), 1000u);
}

}  // namespace
}  // namespace ironcal
