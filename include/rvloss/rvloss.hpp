#pragma once
/// \file rvloss.hpp
/// Umbrella header: RVLoss (runoff vote loss) for self-supervised LiDAR scene flow.

#include "rvloss/clusters.hpp"
#include "rvloss/compute.hpp"
#include "rvloss/dbscan.hpp"
#include "rvloss/errors.hpp"
#include "rvloss/grf.hpp"
#include "rvloss/hdbscan.hpp"
#include "rvloss/kdtree.hpp"
#include "rvloss/loss.hpp"
#include "rvloss/metrics.hpp"
#include "rvloss/nms.hpp"
#include "rvloss/options.hpp"
#include "rvloss/points.hpp"
#include "rvloss/policy.hpp"
#include "rvloss/refine.hpp"
#include "rvloss/votes.hpp"
#include "rvloss/workspace.hpp"
