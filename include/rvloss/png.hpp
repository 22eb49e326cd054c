#pragma once
// Deprecated forwarding header, kept for one release: include "rvloss/io/png.hpp".
#include "rvloss/io/png.hpp"
