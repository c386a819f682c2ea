// A main() for a fuzz target outside libFuzzer: feeds it every file of the directories
// (or files) given, so the seed corpus and every reproducer kept in
// tests/fuzz/regressions/ run in the ordinary test suite and under the sanitizers.
// A finding aborts (fuzz_common.h); otherwise prints the counts and exits 0 (1 when
// nothing at all was accepted: the seeds themselves must parse).
#include <cstdint>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include "fuzz_common.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size);

int main(int argc, char** argv) {
  std::vector<std::filesystem::path> files;
  for (int a = 1; a < argc; ++a) {
    std::error_code ec;
    if (std::filesystem::is_directory(argv[a], ec)) {
      for (const auto& e : std::filesystem::directory_iterator(argv[a]))
        if (e.is_regular_file()) files.push_back(e.path());
    } else if (std::filesystem::exists(argv[a], ec)) {
      files.emplace_back(argv[a]);
    }
  }
  for (const auto& f : files) {
    std::ifstream in(f, std::ios::binary);
    const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
    LLVMFuzzerTestOneInput(reinterpret_cast<const uint8_t*>(bytes.data()), bytes.size());
  }
  std::printf("replayed %zu inputs, %ld accepted\n", files.size(), opmloc::fuzz::accepted);
  return files.empty() || opmloc::fuzz::accepted == 0 ? 1 : 0;
}
