// rvloss.hdbscan() and rvloss.dbscan() (rvloss.HDBSCAN is python/rvloss/clustering.py).

#include <rvloss/cluster/dbscan.hpp>
#include <rvloss/cluster/hdbscan.hpp>
#include <rvloss/cluster/hdbscan_schema.hpp>

#include "bindings.hpp"

namespace rvloss::python {

namespace {

rvloss::HdbscanOptions hdbscan_params(const nb::kwargs& kwargs) {
  return hdbscan_table().read(kwargs, "hdbscan");
}

template <class S>
rvloss::HdbscanResult hdbscan_as(const Array& a, const rvloss::HdbscanOptions& p) {
  const Cloud<S> points(a);
  return translate([&] {
    nb::gil_scoped_release nogil;
    return rvloss::hdbscan_full(points.map(), p);
  });
}

rvloss::HdbscanResult hdbscan_full(nb::handle points, const nb::kwargs& kwargs) {
  const Array a = import_array(points, "points");
  const int bytes = cloud_bytes(a, "points");
  const rvloss::HdbscanOptions p = hdbscan_params(kwargs);
  return bytes == 4 ? hdbscan_as<float>(a, p) : hdbscan_as<double>(a, p);
}

template <class S>
Eigen::VectorXi dbscan_as(const Array& a, double eps, int min_points, int threads) {
  const Cloud<S> points(a);
  return translate([&] {
    nb::gil_scoped_release nogil;
    return rvloss::dbscan(points.map(), eps, min_points, threads);
  });
}

}  // namespace

void bind_clustering(nb::module_& m) {
  const std::string params_doc = hdbscan_table().doc();
  m.def(
      "hdbscan",
      [](nb::handle points, const nb::kwargs& kwargs) {
        return to_numpy(hdbscan_full(points, kwargs).labels);
      },
      nb::arg("points").none(), nb::arg("params"),
      nb::sig(keep("def hdbscan(points: numpy.typing.ArrayLike, *" + hdbscan_table().signature() +
                   ") -> numpy.typing.NDArray[numpy.int32]")),
      keep("HDBSCAN labels of a cloud, with the semantics and defaults of the `hdbscan` package\n"
           "(metric='euclidean', exact minimum spanning tree). Releases the GIL.\n\n"
           "Parameters\n----------\n"
           "points : (N, 3) float32 or float64 array\n"
           "    The cloud, metres (N >= 2, finite).\n" +
           params_doc +
           "\nReturns\n-------\nlabels : (N,) int32 array\n"
           "    -1 = noise, clusters 0, 1, ... in the package's order.\n"
           "\nRaises\n------\nTypeError\n    points not an (N, 3) float array, a parameter of the "
           "wrong type.\nValueError\n    Fewer than 2 points, NaN or inf, a parameter out of "
           "range; the message starts\n    with the argument's name.\n"));

  m.def(
      "_hdbscan_full",
      [](nb::handle points, const nb::kwargs& kwargs) {
        rvloss::HdbscanResult r = hdbscan_full(points, kwargs);
        return nb::make_tuple(to_numpy(std::move(r.labels)), to_numpy(std::move(r.probabilities)),
                              to_numpy(std::move(r.cluster_persistence)));
      },
      nb::arg("points").none(), nb::arg("params"),
      nb::sig(keep("def _hdbscan_full(points: numpy.typing.ArrayLike, *" +
                   hdbscan_table().signature() +
                   ") -> tuple[numpy.typing.NDArray[numpy.int32], "
                   "numpy.typing.NDArray[numpy.float64], numpy.typing.NDArray[numpy.float64]]")),
      "hdbscan() with the membership probabilities (N,) and cluster persistence (C,).");

  m.def(
      "dbscan",
      [](nb::handle points, nb::handle eps, nb::handle min_points, nb::handle num_threads) {
        const Array a = import_array(points, "points");
        const int bytes = cloud_bytes(a, "points");
        const double e = detail::cast_value<double>(eps, "eps");
        const int mp = detail::cast_value<int>(min_points, "min_points");
        const int nt = detail::cast_value<int>(num_threads, "num_threads");
        return to_numpy(bytes == 4 ? dbscan_as<float>(a, e, mp, nt)
                                   : dbscan_as<double>(a, e, mp, nt));
      },
      nb::arg("points").none(), nb::arg("eps").none(), nb::arg("min_points").none(), nb::kw_only(),
      nb::arg("num_threads").none() = 0,
      nb::sig("def dbscan(points: numpy.typing.ArrayLike, eps: float, min_points: int, *, "
              "num_threads: int = 0) -> numpy.typing.NDArray[numpy.int32]"),
      "DBSCAN labels of a cloud: a point is a core point when at least min_points points\n"
      "(itself included) lie within eps of it; clusters are the connected core points plus the\n"
      "border points they reach. Clusters are numbered 0, 1, ... by their smallest core point;\n"
      "a border point reached by several clusters joins the lowest-numbered. Releases the GIL.\n\n"
      "Parameters\n----------\n"
      "points : (N, 3) float32 or float64 array\n    The cloud, metres (finite).\n"
      "eps : float\n    Neighbourhood radius, metres; finite, > 0.\n"
      "min_points : int\n    Points within eps (itself included) that make a core point; >= 1.\n"
      "num_threads : int, default 0\n    Worker threads, 0 = all cores; the result does not "
      "depend on it.\n"
      "\nReturns\n-------\nlabels : (N,) int32 array\n    -1 = noise, clusters 0, 1, ...\n"
      "\nRaises\n------\nTypeError\n    points not an (N, 3) float array, an argument of the "
      "wrong type.\nValueError\n    NaN or inf, eps or min_points out of range; the message "
      "starts with the\n    argument's name.\n");
}

}  // namespace rvloss::python
