#pragma once
// Deprecated forwarding header, kept for one release: include "rvloss/io/npy.hpp".
#include "rvloss/io/npy.hpp"
