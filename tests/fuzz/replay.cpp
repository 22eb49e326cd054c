// fuzz_replay TARGET PATH...: runs the entry function of fuzz target TARGET (npy, compute,
// cluster) over every file named, or found below a folder named (in name
// order), without libFuzzer, so that any compiler replays the seed and regression corpora.
// Exits 0 when every input ran; a broken invariant aborts with its message.

#include <algorithm>
#include <cstdint>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include "fuzz.hpp"

int main(int argc, char** argv) {
  namespace fs = std::filesystem;
  using Entry = int (*)(const std::uint8_t*, std::size_t);
  const struct {
    const char* name;
    Entry entry;
  } targets[] = {{"npy", rvloss_fuzz::npy_one},
                 {"compute", rvloss_fuzz::compute_one},
                 {"cluster", rvloss_fuzz::cluster_one}};
  Entry entry = nullptr;
  for (const auto& t : targets)
    if (argc > 1 && std::strcmp(argv[1], t.name) == 0) entry = t.entry;
  if (!entry) {
    std::fprintf(stderr, "usage: fuzz_replay npy|compute|cluster PATH...\n");
    return 2;
  }
  std::vector<fs::path> files;
  for (int i = 2; i < argc; ++i) {
    if (fs::is_directory(argv[i])) {
      for (const auto& e : fs::recursive_directory_iterator(argv[i]))
        if (e.is_regular_file()) files.push_back(e.path());
    } else if (fs::exists(argv[i])) {
      files.push_back(argv[i]);
    } else {
      std::fprintf(stderr, "fuzz_replay: no such file or folder: %s\n", argv[i]);
      return 2;
    }
  }
  std::sort(files.begin(), files.end());
  for (const fs::path& f : files) {
    std::ifstream in(f, std::ios::binary);
    const std::vector<char> bytes((std::istreambuf_iterator<char>(in)),
                                  std::istreambuf_iterator<char>());
    std::fprintf(stderr, "fuzz_replay %s: %s (%zu bytes)\n", argv[1], f.string().c_str(),
                 bytes.size());
    entry(reinterpret_cast<const std::uint8_t*>(bytes.data()), bytes.size());
  }
  std::printf("fuzz_replay %s: %zu inputs\n", argv[1], files.size());
  return 0;
}
