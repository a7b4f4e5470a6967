#include "ironcal/log_csv.h"

#include <fstream>
#include <iterator>
#include <limits>
#include <sstream>

#include <zlib.h>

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

TEST(LogCsv, CellsAndNumbersAreReadAsStrtodReadsThem) {
  // Quoted and padded cells, CRLF, and the number forms std::from_chars does
  // not take ("+", hex, out of range), which go to strtod.
  const SensorLog log = read(std::string(kHeader) +
                             "0, 1.5 ,\"2\",+3,0x1p3,.5,5.,1e400,-inf,1e-310\r\n"
                             "\"0.01\",1,2,3,4,5,6,7,8,9\n"
                             "0.02,1,2,3,4,5,6,7,8,9\n");
  ASSERT_EQ(log.size(), 3u);
  EXPECT_EQ(log.gyr[0], Vec3d(1.5, 2, 3));
  EXPECT_EQ(log.acc[0], Vec3d(8, 0.5, 5));
  EXPECT_EQ(log.mag[0].x(), std::numeric_limits<double>::infinity());
  EXPECT_EQ(log.mag[0].y(), -std::numeric_limits<double>::infinity());
  EXPECT_EQ(log.mag[0].z(), 1e-310);
  EXPECT_DOUBLE_EQ(log.t[1], 0.01);
  EXPECT_EQ(log.mag[2], Vec3d(7, 8, 9));
  EXPECT_THAT([] { read(std::string(kHeader) + "0,1,2,3,4,5,6,7,8,1.5e\n"); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("log.csv:2, column 'mz': '1.5e' is not a number")));
  EXPECT_THAT([] { read("t;gx;gy;gz;ax;ay;az;mx;my;mz\n0;1;2;3;4;5;6;7;8;1,5\n"); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("decimal comma")));
  // A row with fewer cells after a full one: counted, not read from the last row's cells.
  EXPECT_THAT([] { read(std::string(kHeader) + "0,1,2,3,4,5,6,7,8,9\n0.01,1,2\n0.02,1,2,3,4,5,6,7,8,9\n"); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("log.csv:3: expected 10 cells, got 3")));
}

TEST(LogCsv, HeadersWithUnitsAreRecognisedAndConverted) {
  // The x-io Fusion example's layout (shared/data/xio): deg/s, g, uT.
  CsvReadReport rep;
  const SensorLog log = read(
      "Time (s),Gyroscope X (deg/s),Gyroscope Y (deg/s),Gyroscope Z (deg/s),Accelerometer X (g),"
      "Accelerometer Y (g),Accelerometer Z (g),Magnetometer X (uT),Magnetometer Y (uT),Magnetometer Z (uT)\n"
      "0,180,0,-90,0,0,1,15.3,0.43,-41.1\n", &rep);
  EXPECT_EQ(rep.gyro_unit, "deg/s");
  EXPECT_EQ(rep.acc_unit, "g");
  EXPECT_EQ(rep.columns.at("gx"), "Gyroscope X (deg/s)");
  EXPECT_NEAR(log.gyr[0].x(), M_PI, 1e-12);
  EXPECT_NEAR(log.gyr[0].z(), -M_PI / 2, 1e-12);
  EXPECT_NEAR(log.acc[0].z(), 9.80665, 1e-12);
  EXPECT_NEAR(log.mag[0].x(), 15.3, 1e-12);
}

TEST(LogCsv, ExplicitColumnsAndUnits) {
  CsvLayout layout;
  layout.columns = {{"t", "stamp"}, {"gx", "wx"}, {"gy", "wy"}, {"gz", "wz"}, {"ax", "fx"}, {"ay", "fy"},
                    {"az", "fz"}, {"mx", "bx"}, {"my", "by"}, {"mz", "bz"}};
  layout.time_unit = "ms";
  layout.mag_unit = "nT";
  layout.gyro_unit = "deg/s";
  std::istringstream in("stamp,wx,wy,wz,fx,fy,fz,bx,by,bz\n1500,90,0,0,0,0,9.8,20000,0,-40000\n");
  const SensorLog log = read_log_csv(in, "custom.csv", nullptr, layout);
  EXPECT_DOUBLE_EQ(log.t[0], 1.5);
  EXPECT_NEAR(log.gyr[0].x(), M_PI / 2, 1e-12);
  EXPECT_NEAR(log.mag[0].x(), 20.0, 1e-12);
  EXPECT_NEAR(log.mag[0].z(), -40.0, 1e-12);
  for (const auto& [u, f] : std::vector<std::pair<std::string, double>>{{"mG", 0.1}, {"G", 100.0}, {"T", 1e6}, {"uT", 1.0}}) {
    EXPECT_DOUBLE_EQ(unit_factor("mag", u), f) << u;
  }
  EXPECT_DOUBLE_EQ(unit_factor("time", "us"), 1e-6);
  EXPECT_DOUBLE_EQ(unit_factor("time", "ns"), 1e-9);
  EXPECT_THAT([] { unit_factor("mag", "furlong"); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("unknown mag unit 'furlong' (accepted: ut")));
  CsvLayout bad;
  bad.columns = {{"t", "nope"}};
  std::istringstream in2(kHeader);
  EXPECT_THAT([&] { read_log_csv(in2, "x.csv", nullptr, bad); },
              ThrowsMessage<std::invalid_argument>(HasSubstr("no column named 'nope' (for t)")));
}

TEST(LogCsv, PlausibilityCatchesLikelyUnitMistakes) {
  // g read as m/s², gauss read as µT, deg/s read as rad/s.
  const SensorLog g = read(std::string(kHeader) + "0,0,0,0,0,0,1.0,20,0,-40\n0.01,0,0,0,0,0,1.0,20,0,-40\n");
  EXPECT_THAT(unit_problems(g), ::testing::ElementsAre(HasSubstr("looks like g")));
  const SensorLog G = read(std::string(kHeader) + "0,0,0,0,0,0,9.8,0.2,0,-0.4\n");
  EXPECT_THAT(unit_problems(G), ::testing::ElementsAre(HasSubstr("gauss")));
  const SensorLog d = read(std::string(kHeader) + "0,90,0,0,0,0,9.8,20,0,-40\n");
  EXPECT_THAT(unit_problems(d), ::testing::ElementsAre(HasSubstr("deg/s")));
  EXPECT_TRUE(unit_problems(read_log_csv(test::test_data("broad02_slow_rotation_35-85s.csv"))).empty());
  // Time in µs read as seconds (3500 s between samples), in s read as ms.
  SensorLog us = read_log_csv(test::test_data("broad02_slow_rotation_35-85s.csv"));
  SensorLog ms = us;
  for (double& t : us.t) t *= 1e6;
  for (double& t : ms.t) t *= 1e-3;
  EXPECT_THAT(unit_problems(us), ::testing::ElementsAre(HasSubstr("time given in us or ns")));
  EXPECT_THAT(unit_problems(ms), ::testing::ElementsAre(HasSubstr("read as ms or us")));
}

TEST(LogCsv, GzipCompressedFilesAreRead) {
  const std::string path = ::testing::TempDir() + "/ironcal_log.csv.gz";
  std::ifstream src(test::test_data("broad02_slow_rotation_35-85s.csv"));
  std::stringstream text;
  text << src.rdbuf();
  gzFile f = gzopen(path.c_str(), "wb");
  ASSERT_NE(f, nullptr);
  gzwrite(f, text.str().data(), static_cast<unsigned>(text.str().size()));
  gzclose(f);
  CsvReadReport rep;
  const SensorLog log = read_log_csv(path, &rep);
  EXPECT_TRUE(rep.gzip);
  EXPECT_EQ(log.size(), 14286u);
  // Truncated gzip: the complete rows are kept, the partial last line dropped.
  std::ifstream whole(path, std::ios::binary);
  std::string bytes((std::istreambuf_iterator<char>(whole)), std::istreambuf_iterator<char>());
  const std::string cut = ::testing::TempDir() + "/ironcal_cut.csv.gz";
  std::ofstream(cut, std::ios::binary) << bytes.substr(0, bytes.size() / 2);
  CsvReadReport rep2;
  const SensorLog part = read_log_csv(cut, &rep2);
  EXPECT_GT(part.size(), 1000u);
  EXPECT_LT(part.size(), 14286u);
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
