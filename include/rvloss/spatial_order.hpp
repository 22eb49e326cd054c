#pragma once
// Deprecated forwarding header, kept for one release: include "rvloss/ann/spatial_order.hpp".
#include "rvloss/ann/spatial_order.hpp"
