#pragma once
// Deprecated forwarding header, kept for one release: include "rvloss/viz/bev.hpp".
#include "rvloss/viz/bev.hpp"
