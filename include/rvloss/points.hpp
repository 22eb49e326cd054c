#pragma once
// Deprecated forwarding header, kept for one release: include "rvloss/points/checks.hpp".
#include "rvloss/points/checks.hpp"
