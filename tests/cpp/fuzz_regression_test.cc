// Replays every input in tests/fuzz/corpus/ (the seed corpus and every input
// a fuzzing run found to crash, tools/fuzz.sh) through the fuzz entry points.
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include <gtest/gtest.h>

#include "fuzz_targets.h"

namespace {

std::vector<std::vector<std::uint8_t>> corpus(const std::string& name) {
  std::vector<std::vector<std::uint8_t>> out;
  const std::filesystem::path dir = std::filesystem::path(IRONCAL_FUZZ_CORPUS) / name;
  for (const auto& e : std::filesystem::directory_iterator(dir)) {
    std::ifstream in(e.path(), std::ios::binary);
    out.emplace_back(std::istreambuf_iterator<char>(in), std::istreambuf_iterator<char>());
  }
  return out;
}

TEST(FuzzRegression, CsvReaderCorpus) {
  const auto inputs = corpus("csv");
  ASSERT_GE(inputs.size(), 5u);
  for (const auto& d : inputs) ironcal::fuzz::csv_reader(d.data(), d.size());
}

TEST(FuzzRegression, UpdateApiCorpus) {
  const auto inputs = corpus("update");
  ASSERT_GE(inputs.size(), 3u);
  for (const auto& d : inputs) ironcal::fuzz::update_api(d.data(), d.size());
}

}  // namespace
