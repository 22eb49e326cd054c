#pragma once
// Deprecated forwarding header, kept for one release: include "rvloss/vote/clusters.hpp".
#include "rvloss/vote/clusters.hpp"
