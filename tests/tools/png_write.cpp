// png_write: encodes raw 8-bit RGB bytes (row-major, 3 * W * H) with rvloss::png, for the
// zlib cross-check in tests/parity/png_zlib_check.py.
//
//   png_write W H IN.rgb OUT.png

#include <cstdio>
#include <cstdlib>
#include <exception>
#include <fstream>
#include <iterator>
#include <string>
#include <vector>

#include "rvloss/io/png.hpp"

int main(int argc, char** argv) {
  if (argc != 5) {
    std::fprintf(stderr, "usage: png_write W H IN.rgb OUT.png\n");
    return 2;
  }
  try {
    std::ifstream in(argv[3], std::ios::binary);
    if (!in) throw std::runtime_error(std::string("cannot read ") + argv[3]);
    const std::vector<std::uint8_t> rgb((std::istreambuf_iterator<char>(in)),
                                        std::istreambuf_iterator<char>());
    rvloss::png::write(argv[4], std::atoi(argv[1]), std::atoi(argv[2]), rgb);
    return 0;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "png_write: %s\n", e.what());
    return 1;
  }
}
