// cluster_report: the runoff vote of the largest clusters of a frame pair, candidate by
// candidate, as JSON (for experiments/results.py "Why the static error rises on av2-demo").
//
//   cluster_report DIR FLOW_NAME OUT.json [--clusters N] [--k K] [--step S] [--labels L.npy]
//
// DIR is laid out like shared/data/av2-demo (pc0, pc1, FLOW_NAME, optional ground0/ground1 and
// flow0 .npy). As experiments/results.py refines: float clouds, ground removed, HDBSCAN with
// OpenSceneFlow's settings. For each of the N largest clusters (default 3) it writes the size, the
// extent along x, y and along its principal axis, the fraction of points with ground-truth speed <
// 0.05 m, the stage-1 candidates (bin, stage-1 votes), for each candidate its stage-2 votes by bin
// (the top ones), the stage-2 votes of all candidates in its bin, its consistency score, the
// stage-2 histogram's top bins with the votes each candidate cast there, and the rigid flows
// refine() selects with Selection::votes and Selection::consistency (checked against this report's
// own counts; exit 1 if they disagree).
// --labels writes the HDBSCAN labels of every row of pc0 (int32; -1 noise, -2 ground).

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <exception>
#include <filesystem>
#include <fstream>
#include <map>
#include <rvloss/io/npy.hpp>
#include <rvloss/rvloss.hpp>
#include <sstream>
#include <string>
#include <utility>
#include <vector>

namespace {

using Cloud = Eigen::Matrix<float, Eigen::Dynamic, 3>;
using BinIx = std::pair<int, int>;

Cloud keep_rows(const Cloud& m, const Eigen::VectorXi& keep) {
  Cloud out((keep.array() != 0).count(), 3);
  for (Eigen::Index i = 0, r = 0; i < m.rows(); ++i)
    if (keep[i]) out.row(r++) = m.row(i);
  return out;
}

std::string bin_json(const BinIx& b) {
  return "[" + std::to_string(b.first) + ", " + std::to_string(b.second) + "]";
}

BinIx bin_of(rvloss::Key k) {
  return {rvloss::key_x(k), rvloss::key_y(k)};
}

int bin_total(const std::vector<int>& by_candidate) {
  int n = 0;
  for (const int v : by_candidate) n += v;
  return n;
}

}  // namespace

int main(int argc, char** argv) {
  if (argc < 4) {
    std::fprintf(stderr,
                 "usage: cluster_report DIR FLOW_NAME OUT.json [--clusters N] [--k K] [--step S] "
                 "[--labels L.npy]\n");
    return 2;
  }
  try {
    namespace npy = rvloss::npy;
    const std::string dir = argv[1], flow_name = argv[2], out_path = argv[3];
    rvloss::Options opt;
    std::size_t n_report = 3;
    std::string labels_path;
    for (int a = 4; a + 1 < argc; a += 2) {
      const std::string f = argv[a];
      if (f == "--clusters")
        n_report = std::stoul(argv[a + 1]);
      else if (f == "--k")
        opt.k = std::stoi(argv[a + 1]);
      else if (f == "--step")
        opt.voting_step = std::stod(argv[a + 1]);
      else if (f == "--labels")
        labels_path = argv[a + 1];
      else
        throw std::runtime_error("unknown option " + f);
    }
    const auto exists = [&](const char* n) { return std::filesystem::exists(dir + "/" + n); };
    const Cloud P0 = npy::load_matrix<float>(dir + "/pc0.npy", 3);
    const Cloud P1 = npy::load_matrix<float>(dir + "/pc1.npy", 3);
    const Cloud F0 = npy::load_matrix<float>(dir + "/" + flow_name + ".npy", 3);
    Eigen::VectorXi keep0 = Eigen::VectorXi::Ones(P0.rows()),
                    keep1 = Eigen::VectorXi::Ones(P1.rows());
    if (exists("ground0.npy") && exists("ground1.npy")) {
      keep0 = 1 - npy::load_labels(dir + "/ground0.npy").array().min(1);
      keep1 = 1 - npy::load_labels(dir + "/ground1.npy").array().min(1);
    }
    const Cloud Q0 = keep_rows(P0, keep0), Q1 = keep_rows(P1, keep1), G0 = keep_rows(F0, keep0);
    Cloud gt;
    if (exists("flow0.npy")) gt = keep_rows(npy::load_matrix<float>(dir + "/flow0.npy", 3), keep0);
    const Eigen::VectorXi c0 = rvloss::hdbscan(Q0, rvloss::HdbscanOptions::opensceneflow());
    if (!labels_path.empty()) {
      Eigen::VectorXi full = Eigen::VectorXi::Constant(P0.rows(), -2);
      for (Eigen::Index i = 0, r = 0; i < P0.rows(); ++i)
        if (keep0[i]) full[i] = c0[r++];
      npy::save_matrix(labels_path + ".tmp.npy", full);
      std::filesystem::rename(labels_path + ".tmp.npy", labels_path);
    }

    const auto [plan, cand] = rvloss::grf(Q0, Q1, G0, c0, opt);
    rvloss::Options cons = opt;
    cons.selection = rvloss::Selection::consistency;
    const auto by_votes = rvloss::refine(Q0, Q1, G0, c0, opt);
    const auto by_consistency = rvloss::refine(Q0, Q1, G0, c0, cons);
    const rvloss::KdTree<float> tree(Q1);
    const rvloss::ClusterIndex& ci = plan.clusters;

    std::vector<std::size_t> order(ci.size());
    for (std::size_t c = 0; c < ci.size(); ++c) order[c] = c;
    std::stable_sort(order.begin(), order.end(), [&](std::size_t a, std::size_t b) {
      return ci.cluster_size(a) > ci.cluster_size(b);
    });
    std::ostringstream js;
    js << "{\n  \"points\": " << Q0.rows() << ", \"clusters\": " << ci.size()
       << ", \"step\": " << opt.voting_step << ", \"k\": " << opt.k << ",\n  \"largest\": [";
    bool ok = true;
    for (std::size_t r = 0; r < std::min(n_report, order.size()); ++r) {
      const std::size_t c = order[r];
      const double step = plan.params[c].step;
      std::vector<Eigen::Index> rows;
      for (std::uint32_t pos = ci.offsets[c]; pos < ci.offsets[c + 1]; ++pos)
        rows.push_back(static_cast<Eigen::Index>(ci.order[pos]));
      Eigen::Vector2d lo = Eigen::Vector2d::Constant(INFINITY), hi = -lo,
                      mean = Eigen::Vector2d::Zero();
      for (auto i : rows) {
        const Eigen::Vector2d p = Q0.row(i).head<2>().transpose().cast<double>();
        lo = lo.cwiseMin(p), hi = hi.cwiseMax(p), mean += p;
      }
      mean /= double(rows.size());
      Eigen::Matrix2d cov = Eigen::Matrix2d::Zero();
      for (auto i : rows) {
        const Eigen::Vector2d d = Q0.row(i).head<2>().transpose().cast<double>() - mean;
        cov += d * d.transpose();
      }
      const double angle = 0.5 * std::atan2(2 * cov(0, 1), cov(0, 0) - cov(1, 1));
      const Eigen::Vector2d axis(std::cos(angle), std::sin(angle));
      double along_lo = INFINITY, along_hi = -INFINITY, across_lo = INFINITY, across_hi = -INFINITY;
      for (auto i : rows) {
        const Eigen::Vector2d d = Q0.row(i).head<2>().transpose().cast<double>() - mean;
        const double u = d.dot(axis), v = d.x() * axis.y() - d.y() * axis.x();
        along_lo = std::min(along_lo, u), along_hi = std::max(along_hi, u);
        across_lo = std::min(across_lo, v), across_hi = std::max(across_hi, v);
      }
      std::size_t slow = 0;
      for (auto i : rows) slow += gt.rows() > 0 && gt.row(i).norm() < 0.05f;
      // Stage 2, candidate by candidate, with this report's own NN queries.
      const std::uint32_t o = cand.offsets[c], kc = cand.offsets[c + 1] - o;
      std::map<BinIx, std::vector<int>> by_bin;  // bin -> votes per candidate
      std::vector<int> score(kc, 0);
      for (std::uint32_t j = 0; j < kc; ++j) {
        const Eigen::Vector3f t = cand.flow(plan, c, j).cast<float>();
        const BinIx tb = bin_of(cand.bins[o + j].key);
        for (auto i : rows) {
          const Eigen::Vector3f p = Q0.row(i).transpose();
          const Eigen::Vector3f q =
              Q1.row(static_cast<Eigen::Index>(tree.nearest(Eigen::Vector3f(p + t))));
          const BinIx b{rvloss::quantize(double(q.x()) - double(p.x()), step),
                        rvloss::quantize(double(q.y()) - double(p.y()), step)};
          auto& v = by_bin[b];
          v.resize(kc, 0);
          ++v[j];
          score[j] += std::abs(b.first - tb.first) <= 1 && std::abs(b.second - tb.second) <= 1;
        }
      }
      std::vector<std::pair<int, BinIx>> total;
      for (const auto& kv : by_bin) {
        int n = 0;
        for (int v : kv.second) n += v;
        total.push_back({-n, kv.first});
      }
      std::sort(total.begin(), total.end());
      std::uint32_t best = 0;
      for (std::uint32_t j = 1; j < kc; ++j)
        if (score[j] > score[best]) best = j;
      const auto flow_bin = [&](const rvloss::Points<float>& F) {
        return BinIx{rvloss::quantize(double(F(rows[0], 0)), step),
                     rvloss::quantize(double(F(rows[0], 1)), step)};
      };
      ok = ok && flow_bin(by_votes.rigid) == total.front().second &&
           flow_bin(by_consistency.rigid) == bin_of(cand.bins[o + best].key);
      js << (r ? ",\n" : "\n") << "    {\"label\": " << ci.labels[c]
         << ", \"size\": " << rows.size() << ", \"extent_x\": " << hi.x() - lo.x()
         << ", \"extent_y\": " << hi.y() - lo.y() << ", \"extent_along\": " << along_hi - along_lo
         << ", \"extent_across\": " << across_hi - across_lo
         << ", \"axis_deg\": " << angle * 180.0 / 3.141592653589793
         << ", \"static_fraction\": " << (gt.rows() > 0 ? double(slow) / double(rows.size()) : NAN)
         << ",\n     \"candidates\": [";
      for (std::uint32_t j = 0; j < kc; ++j) {
        const BinIx tb = bin_of(cand.bins[o + j].key);
        const auto it = by_bin.find(tb);
        js << (j ? ", " : "") << "{\"bin\": " << bin_json(tb)
           << ", \"stage1_votes\": " << cand.bins[o + j].count
           << ", \"own_bin_votes\": " << (it == by_bin.end() ? 0 : it->second[j])
           << ", \"bin_total_votes\": " << (it == by_bin.end() ? 0 : bin_total(it->second))
           << ", \"consistency\": " << score[j] << "}";
      }
      js << "],\n     \"stage2_top\": [";
      for (std::size_t b = 0; b < std::min<std::size_t>(8, total.size()); ++b) {
        js << (b ? ", " : "") << "{\"bin\": " << bin_json(total[b].second)
           << ", \"votes\": " << -total[b].first << ", \"by_candidate\": [";
        const auto& v = by_bin[total[b].second];
        for (std::uint32_t j = 0; j < kc; ++j) js << (j ? ", " : "") << v[j];
        js << "]}";
      }
      js << "],\n     \"votes_selects\": " << bin_json(total.front().second)
         << ", \"consistency_selects\": " << bin_json(bin_of(cand.bins[o + best].key)) << "}";
    }
    js << "\n  ]\n}\n";
    const std::string tmp = out_path + ".tmp";
    {
      std::ofstream f(tmp);
      f << js.str();
      if (!f) throw std::runtime_error("cannot write " + tmp);
    }
    std::filesystem::rename(tmp, out_path);
    if (!ok) {
      std::fprintf(stderr, "cluster_report: refine() selected other bins than this report\n");
      return 1;
    }
    std::printf("cluster_report: wrote %s\n", out_path.c_str());
  } catch (const std::exception& e) {
    std::fprintf(stderr, "cluster_report: %s\n", e.what());
    return 1;
  }
  return 0;
}
