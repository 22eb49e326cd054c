#include <iostream>
#include <rvloss/rvloss.hpp>

int main() {
  Eigen::MatrixX3f P0(4, 3), F0(4, 3);
  P0 << 0, 0, 0, 0.2f, 0, 0, 0, 0.2f, 0, 0.2f, 0.2f, 0;
  const Eigen::MatrixX3f P1 = P0.rowwise() + Eigen::RowVector3f(0.5f, 0, 0);
  F0.setConstant(0);
  F0.col(0).setConstant(0.45f);
  const Eigen::VectorXi c = Eigen::VectorXi::Zero(4);
  const auto r = rvloss::compute(P0, P1, F0, c, c);
  std::cout << "loss " << r.loss << " rigid " << r.rigid0.row(0) << "\n";
  return r.rigid0.row(0).isApprox(Eigen::RowVector3f(0.5f, 0, 0)) ? 0 : 1;
}
