// nvcc compile-and-link check of every entry point of rvloss/cuda/rvloss.cuh (no GPU needed:
// run without arguments it only prints the API it was built with).
#include <cstdio>
#include <rvloss/cuda/rvloss.cuh>

namespace {

[[maybe_unused]] void instantiate(cudaStream_t stream) {
  const Eigen::MatrixX3f P = Eigen::MatrixX3f::Zero(4, 3);
  const Eigen::Matrix<float, Eigen::Dynamic, 3, Eigen::RowMajor> R = P;
  const Eigen::VectorXi c = Eigen::VectorXi::Constant(4, -1);
  rvloss::Options opt;
  const rvloss::Result<float> r = rvloss::cuda::compute(P, R, P, c, c, opt, stream);
  const rvloss::RefineResult<float> f = rvloss::cuda::refine(R, P, R, c, opt, stream);
  rvloss::cuda::DeviceWorkspace ws(stream);
  rvloss::cuda::DeviceInputs in;
  rvloss::cuda::DeviceOutputs out;
  rvloss::cuda::compute(in, out, opt, ws);
  rvloss::cuda::compute(in, out, opt, stream);
  const rvloss::cuda::DeviceResult d = rvloss::cuda::compute(in, opt, ws);
  const rvloss::cuda::DeviceResult e = rvloss::cuda::compute(in, opt, stream);
  rvloss::cuda::refine(in, rvloss::cuda::DeviceRefineOutputs{}, opt, ws);
  rvloss::cuda::refine(in, rvloss::cuda::DeviceRefineOutputs{}, opt, stream);
  const rvloss::cuda::DeviceRefineResult g = rvloss::cuda::refine(in, opt, ws);
  const rvloss::cuda::DeviceRefineResult h = rvloss::cuda::refine(in, opt, stream);
  std::printf("%f %d %f %f %zu %zu\n", double(r.loss), int(f.rigid.rows()), double(d.loss),
              double(e.loss), g.rigid.size(), h.free.size());
}

}  // namespace

int main() {
  std::printf("rvloss::cuda compiled for the GPU (Thrust %d)\n", THRUST_VERSION);
  return 0;
}
