#pragma once
// Deprecated forwarding header, kept for one release: include "rvloss/eval/metrics.hpp".
#include "rvloss/eval/metrics.hpp"
