// The per-sample path allocates nothing (malloc_count.h), over the whole
// Calibrator path — the attitude filter, the EKF's start-up window, the
// recursive updates, the change detector and a re-opening after a magnet
// is attached.
#include <cstdlib>
#include <new>

#include <gtest/gtest.h>

#include "ironcal/calibrator.h"
#include "ironcal/simulator.h"

#include "malloc_count.h"

namespace ironcal {
namespace {

using test::allocations_in;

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
