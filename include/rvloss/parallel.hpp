#pragma once
// Deprecated forwarding header, kept for one release: include "rvloss/util/parallel.hpp".
#include "rvloss/util/parallel.hpp"
