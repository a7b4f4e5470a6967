// Streams a simulated log through the public API of an installed ironcal.
#include <cstdio>

#include <ironcal/calibrator.h>
#include <ironcal/simulator.h>

int main() {
  ironcal::SimConfig sc;
  sc.duration = 20.0;
  const ironcal::SimLog s = ironcal::simulate(sc);
  ironcal::Calibrator cal;
  std::size_t j = 0;
  for (std::size_t k = 0; k < s.t_imu.size(); ++k) {
    cal.update_imu(s.t_imu[k], s.gyr[k], s.acc[k]);
    for (; j < s.t_mag.size() && s.t_mag[j] <= s.t_imu[k]; ++j) cal.update_mag(s.t_mag[j], s.mag[j]);
  }
  const double err = (cal.ekf().V() - s.V).norm();
  std::printf("consumer: |V - V_true| = %.3f uT\n", err);
  return err < 1.0 ? 0 : 1;
}
