// The CUDA backend's compute() on the GPU against the CPU backend on all cores, on the
// benchmark pairs of bench_scene.hpp (synthetic LiDAR, DBSCAN clusters, noisy guidance) at
// about 40k and 80k points per sweep, bidirectional, k = 10.
//   BM_CudaCompute: device entry point, inputs and outputs on the GPU, a kept DeviceWorkspace
//                   (a training step); timed to the stream's completion.
//   BM_CudaComputeHost: the host overload (copies in and out, a fresh DeviceWorkspace).
//   BM_CpuCompute: rvloss::compute() on the same float pair, all cores.
#include <benchmark/benchmark.h>

#include <Eigen/Core>
#include <cstdint>
#include <map>
#include <rvloss/cuda/rvloss.cuh>
#include <rvloss/rvloss.hpp>

#include "../bench_scene.hpp"

namespace {

struct FloatPair {
  Eigen::MatrixX3f P0, P1, F0;
  Eigen::VectorXi c0, c1;
};

const FloatPair& pair_of(Eigen::Index n) {
  static std::map<Eigen::Index, FloatPair> cache;
  auto it = cache.find(n);
  if (it == cache.end()) {
    const bench::Pair p = bench::make_pair(n);
    it = cache
             .emplace(n, FloatPair{p.P0.cast<float>(), p.P1.cast<float>(), p.F0.cast<float>(), p.c0,
                                   p.c1})
             .first;
  }
  return it->second;
}

void BM_CudaCompute(benchmark::State& state) {
  const FloatPair& p = pair_of(state.range(0));
  namespace d = rvloss::cuda::detail;
  const auto L0 = static_cast<std::size_t>(p.P0.rows()), L1 = static_cast<std::size_t>(p.P1.rows());
  cudaStream_t stream;
  d::check_cuda(cudaStreamCreate(&stream), "cudaStreamCreate");
  {
    rvloss::cuda::DeviceWorkspace ws(stream);
    const d::Uploaded up = d::upload_inputs(ws, p.P0, p.P1, p.F0, p.c0, p.c1);
    const rvloss::cuda::DeviceInputs& in = up.in;
    d::Buffer<float> loss(ws, 1), grad(ws, 3 * L0);
    rvloss::cuda::DeviceOutputs out;
    out.loss = loss.get();
    out.grad = grad.get();
    const rvloss::Options opt;
    rvloss::cuda::compute(in, out, opt, ws);  // warm-up: fills the DeviceWorkspace's cache
    ws.synchronize();
    for (auto _ : state) {
      rvloss::cuda::compute(in, out, opt, ws);
      ws.synchronize();
    }
    state.counters["L0"] = static_cast<double>(L0);
    state.counters["L1"] = static_cast<double>(L1);
    state.counters["device_MiB"] = static_cast<double>(ws.bytes()) / (1024.0 * 1024.0);
    state.counters["loss"] = static_cast<double>(d::read(ws, loss.get()));
  }
  d::check_cuda(cudaStreamDestroy(stream), "cudaStreamDestroy");
}

void BM_CudaComputeHost(benchmark::State& state) {
  const FloatPair& p = pair_of(state.range(0));
  const rvloss::Options opt;
  for (auto _ : state)
    benchmark::DoNotOptimize(rvloss::cuda::compute(p.P0, p.P1, p.F0, p.c0, p.c1, opt).loss);
}

void BM_CpuCompute(benchmark::State& state) {
  const FloatPair& p = pair_of(state.range(0));
  const rvloss::Options opt;  // all cores
  float loss = 0;
  for (auto _ : state) {
    loss = rvloss::compute(p.P0, p.P1, p.F0, p.c0, p.c1, opt).loss;
    benchmark::DoNotOptimize(loss);
  }
  state.counters["loss"] = static_cast<double>(loss);
  state.counters["threads"] = static_cast<double>(rvloss::resolve_threads(0));
}

}  // namespace

BENCHMARK(BM_CudaCompute)->Arg(40000)->Arg(80000)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_CudaComputeHost)->Arg(40000)->Arg(80000)->Unit(benchmark::kMillisecond)->UseRealTime();
BENCHMARK(BM_CpuCompute)->Arg(40000)->Arg(80000)->Unit(benchmark::kMillisecond)->UseRealTime();

BENCHMARK_MAIN();
