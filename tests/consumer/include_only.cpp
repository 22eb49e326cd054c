#include <rvloss/rvloss.hpp>  // the whole library compiles in a TU of its own
