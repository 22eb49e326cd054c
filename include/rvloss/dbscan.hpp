#pragma once
// Deprecated forwarding header, kept for one release: include "rvloss/cluster/dbscan.hpp".
#include "rvloss/cluster/dbscan.hpp"
