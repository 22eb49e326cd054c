#pragma once
/// \file rvloss.hpp
/// Umbrella header: RVLoss (runoff vote loss) for self-supervised LiDAR scene flow. It includes
/// exactly the loss core (compute(), refine(), Workspace and what they are built from: points/,
/// ann/, vote/, util/) and clustering (cluster/: dbscan(), hdbscan()): the target rvloss::rvloss.
/// The tools are the target rvloss::tools (tools/include/rvloss: rvloss/io/npy.hpp,
/// rvloss/io/png.hpp, rvloss/eval/metrics.hpp, rvloss/viz/bev.hpp, rvloss/synthetic/scene.hpp),
/// included by name; the CUDA backend is rvloss/cuda/rvloss.cuh. docs/design.md shows the
/// layout.

#include "rvloss/ann/kdtree.hpp"
#include "rvloss/ann/spatial_order.hpp"
#include "rvloss/cluster/dbscan.hpp"
#include "rvloss/cluster/hdbscan.hpp"
#include "rvloss/compute.hpp"
#include "rvloss/errors.hpp"
#include "rvloss/options.hpp"
#include "rvloss/points/checks.hpp"
#include "rvloss/points/inputs.hpp"
#include "rvloss/points/traits.hpp"
#include "rvloss/refine.hpp"
#include "rvloss/result.hpp"
#include "rvloss/util/parallel.hpp"
#include "rvloss/util/scratch.hpp"
#include "rvloss/util/timing.hpp"
#include "rvloss/vote/clusters.hpp"
#include "rvloss/vote/grf.hpp"
#include "rvloss/vote/keys.hpp"
#include "rvloss/vote/loss.hpp"
#include "rvloss/vote/nms.hpp"
#include "rvloss/vote/policy.hpp"
#include "rvloss/vote/runoff.hpp"
#include "rvloss/vote/se2.hpp"
#include "rvloss/vote/votes.hpp"
#include "rvloss/workspace.hpp"
