#pragma once
// Deprecated forwarding header, kept for one release: include "rvloss/vote/votes.hpp".
#include "rvloss/vote/votes.hpp"
