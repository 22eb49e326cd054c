#pragma once
// Deprecated forwarding header, kept for one release: include "rvloss/vote/policy.hpp".
#include "rvloss/vote/policy.hpp"
