#pragma once
// Deprecated forwarding header, kept for one release: include "rvloss/vote/loss.hpp".
#include "rvloss/vote/loss.hpp"
