#pragma once
// Deprecated forwarding header, kept for one release: include "rvloss/cluster/hdbscan.hpp".
#include "rvloss/cluster/hdbscan.hpp"
