#pragma once
// Deprecated forwarding header, kept for one release: include "rvloss/ann/kdtree.hpp".
#include "rvloss/ann/kdtree.hpp"
