#pragma once
// Deprecated forwarding header, kept for one release: include "rvloss/vote/runoff.hpp".
#include "rvloss/vote/runoff.hpp"
