#include "ironcal/log_csv.h"

#include <sstream>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "test_util.h"

namespace ironcal {
namespace {

using ::testing::HasSubstr;
using ::testing::ThrowsMessage;

SensorLog read(const std::string& text, CsvReadReport* rep = nullptr) {
  std::istringstream in(text);
  return read_log_csv(in, "log.csv", rep);
}

const char* kHeader = "t,gx,gy,gz,ax,ay,az,mx,my,mz\n";

TEST(LogCsv, ReadsBroadLayoutWithReferenceAndImuOnlyRows) {
  CsvReadReport rep;
  const SensorLog log = read(
      "t,gx,gy,gz,ax,ay,az,mx,my,mz,ref_qw,ref_qx,ref_qy,ref_qz,moving\n"
      "0.0,0.1,0.2,0.3,0,0,9.8,10,20,30,1,0,0,0,0\n"
      "0.0035,0.1,0.2,0.3,0,0,9.8,,,,,,,,0\n",
      &rep);
  ASSERT_EQ(log.size(), 2u);
  EXPECT_TRUE(log.has_mag[0]);
  EXPECT_FALSE(log.has_mag[1]);
  EXPECT_TRUE(log.has_ref[0]);
  EXPECT_FALSE(log.has_ref[1]);
  EXPECT_EQ(log.mag[0], Vec3d(10, 20, 30));
  EXPECT_TRUE(rep.has_reference);
  EXPECT_EQ(rep.rows, 2u);
}

TEST(LogCsv, ReadsTheShippedTrimmedLog) {
  CsvReadReport rep;
  const SensorLog log = read_log_csv(test::test_data("broad02_slow_rotation_35-85s.csv"), &rep);
  EXPECT_EQ(log.size(), 14286u);
  EXPECT_TRUE(rep.has_reference);
  EXPECT_EQ(rep.truncated_last_line, 0u);
}

TEST(LogCsv, ColumnsInAnyOrderAndExtraColumnsIgnored) {
  const SensorLog log = read("mz,extra,t,gx,gy,gz,ax,ay,az,mx,my\n3,x9,0.5,1,2,3,4,5,6,1,2\n");
  EXPECT_DOUBLE_EQ(log.t[0], 0.5);
  EXPECT_EQ(log.mag[0], Vec3d(1, 2, 3));
}

TEST(LogCsv, ClearErrors) {
  EXPECT_THAT([] { read(""); }, ThrowsMessage<std::invalid_argument>(HasSubstr("empty file")));
  EXPECT_THAT([] { read(kHeader); }, ThrowsMessage<std::invalid_argument>(HasSubstr("no data rows")));
  EXPECT_THAT([] { read("t,gx,gy,gz,ax,ay,az,mx,my\n"); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("missing column(s) mz")));
  EXPECT_THAT([] { read(std::string(kHeader) + "0,1,2,3,4,5,6,7,8,abc\n"); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("log.csv:2, column 'mz': 'abc' is not a number")));
  EXPECT_THAT([] { read(std::string(kHeader) + "0,1,2,3\n1,1,2,3,4,5,6,7,8,9\n"); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("log.csv:2: expected 10 cells, got 4")));
  EXPECT_THAT([] { read(std::string("t,gx\0\x01\x02", 8) + "\n1,2\n"); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("binary")));
  EXPECT_THAT([] { read(std::string(kHeader) + std::string(2 << 20, '1') + "\n"); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("longer than 1 MiB")));
  EXPECT_THAT([] { read(std::string(kHeader) + ",1,2,3,4,5,6,7,8,9\n"); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("empty time")));
  EXPECT_THAT([] { read_log_csv("/nonexistent/x.csv"); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("cannot open")));
}

TEST(LogCsv, TruncatedLastLineIsDroppedAndReported) {
  CsvReadReport rep;
  const SensorLog log = read(std::string(kHeader) + "0,1,2,3,4,5,6,7,8,9\n0.01,1,2,3,4", &rep);
  EXPECT_EQ(log.size(), 1u);
  EXPECT_EQ(rep.truncated_last_line, 1u);
}

TEST(LogCsv, NanAndPartlyEmptyTriplesAreReadAsNonFinite) {
  const SensorLog log = read(std::string(kHeader) + "0,nan,2,3,4,5,6,7,,9\n");
  EXPECT_TRUE(log.has_imu[0]);
  EXPECT_TRUE(log.has_mag[0]);
  EXPECT_FALSE(log.gyr[0].allFinite());
  EXPECT_FALSE(log.mag[0].allFinite());
}

TEST(LogCsv, WriteThenReadRoundTrips) {
  const SensorLog a = read_log_csv(test::test_data("broad02_slow_rotation_35-85s.csv"));
  std::stringstream s;
  write_log_csv(s, a);
  const SensorLog b = read_log_csv(s, "roundtrip");
  ASSERT_EQ(a.size(), b.size());
  for (std::size_t i = 0; i < a.size(); i += 97) {
    EXPECT_EQ(a.has_mag[i], b.has_mag[i]);
    EXPECT_EQ(a.has_ref[i], b.has_ref[i]);
    if (a.has_mag[i]) {
      EXPECT_THAT(b.mag[i], test::RelativelyNear(a.mag[i], 1e-9));
    }
  }
}

}  // namespace
}  // namespace ironcal
