#pragma once
// Deprecated forwarding header, kept for one release: include "rvloss/synthetic/scene.hpp".
#include "rvloss/synthetic/scene.hpp"
