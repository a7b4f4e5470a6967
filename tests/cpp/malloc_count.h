// Counting malloc, calloc and realloc (operator new and Eigen go through
// malloc) made by the calling thread: glibc's are replaced by interposition
// and call the real ones (__libc_malloc). Not under AddressSanitizer, which
// owns malloc (IRONCAL_COUNT_MALLOC is then 0). Include in one file per
// test program.
#pragma once

#include <atomic>
#include <cstddef>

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

namespace ironcal::test {
// Per thread: another thread (the online pair's worker) allocates freely.
inline thread_local bool t_counting = false;
inline thread_local long t_allocations = 0;

// Allocations made by this thread in f().
template <typename F>
long allocations_in(F&& f) {
  const long before = t_allocations;
  t_counting = true;
  f();
  t_counting = false;
  return t_allocations - before;
}
}  // namespace ironcal::test

#if IRONCAL_COUNT_MALLOC
extern "C" {
void* __libc_malloc(std::size_t);
void* __libc_calloc(std::size_t, std::size_t);
void* __libc_realloc(void*, std::size_t);
void* malloc(std::size_t n) {
  if (ironcal::test::t_counting) ++ironcal::test::t_allocations;
  return __libc_malloc(n);
}
void* calloc(std::size_t n, std::size_t m) {
  if (ironcal::test::t_counting) ++ironcal::test::t_allocations;
  return __libc_calloc(n, m);
}
void* realloc(void* p, std::size_t n) {
  if (ironcal::test::t_counting) ++ironcal::test::t_allocations;
  return __libc_realloc(p, n);
}
}
#endif
