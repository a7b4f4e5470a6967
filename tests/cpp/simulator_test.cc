#include "ironcal/simulator.h"

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "ironcal/calibrate.h"
#include "ironcal/mahony.h"
#include "ironcal/rotation.h"
#include "test_util.h"

namespace ironcal {
namespace {

using test::RelativelyNear;

TEST(Simulator, DeterministicForASeedAndDifferentAcrossSeeds) {
  SimConfig c;
  c.duration = 2.0;
  const SimLog a = simulate(c), b = simulate(c);
  EXPECT_EQ(a.mag.back(), b.mag.back());
  EXPECT_EQ(a.gyr.back(), b.gyr.back());
  c.seed = 2;
  EXPECT_NE(simulate(c).mag.back(), a.mag.back());
}

TEST(Simulator, NoiseFreeSensorsMatchTheTruth) {
  for (Motion m : {Motion::kFigure8, Motion::kPhoneCall, Motion::kWalking, Motion::kShaking,
                   Motion::kStatic}) {
    SimConfig c;
    c.motion = m;
    c.duration = 5.0;
    c.gyro_noise = 0.0;
    c.acc_noise = 0.0;
    c.sigma_m = 0.0;
    const SimLog s = simulate(c);
    for (std::size_t j = 0; j < s.t_mag.size(); j += 37) {
      EXPECT_THAT(s.Bc[j], RelativelyNear(Vec3d(s.q_es_mag[j].conjugate() * s.m_e), 1e-12));
      EXPECT_THAT(s.mag[j], RelativelyNear(Vec3d(s.W * s.Bc[j] + s.V), 1e-12));
      EXPECT_NEAR(s.Bc[j].norm(), 52.6, 1e-9);
    }
    // Integrating the gyro reproduces the truth attitude.
    Eigen::Quaterniond q = s.q_es_imu[0];
    for (std::size_t k = 1; k < s.t_imu.size(); ++k) q = q * quat_exp(s.gyr[k] * 0.01);
    EXPECT_LT(rotation_angle_between(q, s.q_es_imu.back()), 1e-8) << motion_name(m);
  }
}

TEST(Simulator, AccelerometerReadsPlusGUpAtRest) {
  SimConfig c;
  c.motion = Motion::kStatic;
  c.acc_noise = 0.0;
  c.duration = 1.0;
  const SimLog s = simulate(c);
  // Rotated into the earth frame the specific force is +g along up (ENU).
  EXPECT_THAT(Vec3d(s.q_es_imu[10] * s.acc[10]), RelativelyNear(Vec3d(0, 0, kGravity), 1e-12));
  // Earth field: north and down in the northern hemisphere, given dip.
  EXPECT_NEAR(s.m_e.x(), 0.0, 1e-12);
  EXPECT_GT(s.m_e.y(), 0.0);
  EXPECT_LT(s.m_e.z(), 0.0);
}

TEST(Simulator, RatesAndRestAfter) {
  SimConfig c;
  c.duration = 10.0;
  c.rest_after = 5.0;
  c.imu_rate = 200.0;
  c.mag_rate = 50.0;
  const SimLog s = simulate(c);
  EXPECT_EQ(s.t_imu.size(), 3001u);
  EXPECT_EQ(s.t_mag.size(), 751u);
  EXPECT_LT(rotation_angle_between(s.q_es_imu[2200], s.q_es_imu[2900]), 1e-12);  // resting
  const SensorLog log = to_sensor_log(s);
  EXPECT_EQ(log.size(), 3001u);  // every 4th IMU row also holds a magnetometer reading
  std::size_t mags = 0;
  for (auto h : log.has_mag) mags += h;
  EXPECT_EQ(mags, 751u);
}

TEST(Simulator, BadConfigAndNames) {
  SimConfig c;
  c.duration = -1.0;
  EXPECT_THROW(simulate(c), std::invalid_argument);
  EXPECT_EQ(motion_from_name("phone_call"), Motion::kPhoneCall);
  EXPECT_THAT([] { motion_from_name("jog"); },
              ::testing::ThrowsMessage<std::invalid_argument>(::testing::HasSubstr("figure8")));
}

}  // namespace
}  // namespace ironcal
