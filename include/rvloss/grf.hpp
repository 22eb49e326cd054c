#pragma once
// Deprecated forwarding header, kept for one release: include "rvloss/vote/grf.hpp".
#include "rvloss/vote/grf.hpp"
