#pragma once
// Deprecated forwarding header, kept for one release: include "rvloss/vote/nms.hpp".
#include "rvloss/vote/nms.hpp"
