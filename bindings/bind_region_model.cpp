// Thin bindings of the region model (cgp_region_model_*); the Pythonic class is python/cgp/region_model.py.
#include "common.hpp"

#include <vector>

namespace cgp_py {

namespace {

using model_ptr = unique_handle<cgp_region_model, cgp_region_model_destroy>;

// Owns its cgp_region_model, or is a read-only view of one another object owns (a style's: the Python object
// that returns the view keeps that owner alive, py::keep_alive). The view's mutators raise StateError.
struct RegionModel {
    model_ptr h;
    const cgp_region_model *view = nullptr;
    size_t M = 0, R = 0, d = 0;

    explicit RegionModel(cgp_region_model *p) : h(p) { refresh(); }
    struct borrowed {};
    RegionModel(const cgp_region_model *p, borrowed) : view(p) { refresh(); }
    const cgp_region_model *get() const { return h ? h.get() : view; }
    cgp_region_model *mutable_model(const char *what) {
        if (!h) {
            cgp_error e{};
            e.status = CGP_ERR_BAD_STATE;
            snprintf(e.msg, sizeof e.msg,
                     "%s: this region model is a read-only view of a style's (copy it to change it)", what);
            raise_error(e);
        }
        return h.get();
    }
    void refresh() {
        cgp_error e{};
        check(cgp_region_model_shape(get(), &M, &R, &d, &e), e);
    }
};

std::unique_ptr<RegionModel> fit(py::handle markers_obj, py::handle regions_obj, size_t n_regions, double variance,
                                 py::object components, uint64_t seed, int max_iter, double tol, double static_tol,
                                 int threads, py::object progress) {
    PyProgress pp{progress, std::nullopt};
    darray markers = to_darray(markers_obj, "markers");
    require_shape(markers, "markers", {-1, -1, 3});
    iarray regions = to_iarray(regions_obj, "marker_regions");
    require_shape(regions, "marker_regions", {markers.shape(1)});
    std::vector<int64_t> comps;
    cgp_region_model_opts o = cgp_region_model_opts_default();
    o.variance = variance;
    o.seed = seed;
    o.ica_max_iter = max_iter;
    o.ica_tol = tol;
    o.static_tol = static_tol;
    o.threads = threads;
    o.progress = PyProgress::fn_of(progress);
    o.progress_user = &pp;
    if (!components.is_none()) {
        iarray c = to_iarray(components, "components");
        require_shape(c, "components", {(py::ssize_t)n_regions});
        comps.assign(c.data(), c.data() + n_regions);
        o.components = comps.data();
    }
    cgp_region_model *out = nullptr;
    cgp_error e{};
    cgp_status st;
    {
        py::gil_scoped_release nogil;
        st = cgp_region_model_fit(markers.data(), (size_t)markers.shape(0), (size_t)markers.shape(1), regions.data(),
                                  n_regions, &o, &out, &e);
    }
    pp.rethrow();
    check(st, e);
    return std::make_unique<RegionModel>(out);
}

std::unique_ptr<RegionModel> load(const std::string &path) {
    cgp_region_model *out = nullptr;
    const char *cpath = c_path(path);
    cgp_error e{};
    cgp_status st;
    {
        py::gil_scoped_release nogil;
        st = cgp_region_model_load(cpath, nullptr, &out, &e);
    }
    check(st, e);
    return std::make_unique<RegionModel>(out);
}

}  // namespace

const cgp_region_model *region_model_handle_of(const py::handle &obj, const char *arg) {
    if (!py::isinstance<RegionModel>(obj))
        type_error(std::string(arg) + " must be a cgp._cgp.RegionModel, got " +
                   std::string(py::str(py::type::of(obj).attr("__name__"))));
    const cgp_region_model *m = obj.cast<const RegionModel &>().get();
    if (m == nullptr) value_error(std::string(arg) + " holds no region model");
    return m;
}

// For bind_style.cpp: a cgp._cgp.RegionModel viewing `model` (borrowed, read-only; the caller keeps the owner
// alive), e.g. a style's cgp_style_region_model.
py::object region_model_view_object(const cgp_region_model *model) {
    return py::cast(std::make_unique<RegionModel>(model, RegionModel::borrowed{}));
}

void bind_region_model(py::module_ &m) {
    py::class_<RegionModel>(m, "RegionModel", "Handle of a cgp_region_model (use cgp.RegionModel)")
        .def_static("fit", &fit, py::arg("markers"), py::arg("marker_regions"), py::arg("n_regions"),
                    py::arg("variance") = 0.95, py::arg("components") = py::none(), py::arg("seed") = 0,
                    py::arg("max_iter") = 200, py::arg("tol") = 1e-4, py::arg("static_tol") = 1e-6,
                    py::arg("threads") = 0, py::arg("progress") = py::none())
        .def_static("load", &load, py::arg("path"))
        .def("save",
             [](const RegionModel &self, const std::string &path) {
                 const char *cpath = c_path(path);
                 cgp_error e{};
                 cgp_status st;
                 {
                     py::gil_scoped_release nogil;
                     st = cgp_region_model_save(self.get(), cpath, &e);
                 }
                 check(st, e);
             },
             py::arg("path"))
        .def_property_readonly("is_view", [](const RegionModel &s) { return !s.h; })
        .def("copy",
             [](const RegionModel &self) {
                 cgp_region_model *out = nullptr;
                 cgp_error e{};
                 check(cgp_region_model_copy(self.get(), &out, &e), e);
                 return std::make_unique<RegionModel>(out);
             })
        .def_property_readonly("n_markers", [](const RegionModel &s) { return s.M; })
        .def_property_readonly("n_regions", [](const RegionModel &s) { return s.R; })
        .def_property_readonly("n_features", [](const RegionModel &s) { return s.d; })
        .def_property_readonly("length_scale",
                               [](const RegionModel &s) {
                                   double L = 0;
                                   cgp_error err;
                                   check(cgp_region_model_length_scale(s.get(), &L, &err), err);
                                   return L;
                               })
        .def("encode",
             [](const RegionModel &self, py::handle obj, int threads) {
                 darray x = to_darray(obj, "markers");
                 require_shape(x, "markers", {-1, (py::ssize_t)self.M, 3});
                 darray y({(py::ssize_t)x.shape(0), (py::ssize_t)self.d});
                 cgp_error e{};
                 cgp_status st;
                 {
                     py::gil_scoped_release nogil;
                     st = cgp_region_model_encode(self.get(), x.data(), (size_t)x.shape(0), (size_t)x.shape(1),
                                                  y.mutable_data(), threads, &e);
                 }
                 check(st, e);
                 return y;
             },
             py::arg("markers"), py::arg("threads") = 0)
        .def("decode",
             [](const RegionModel &self, py::handle obj, int threads) {
                 darray y = to_darray(obj, "features");
                 require_shape(y, "features", {-1, (py::ssize_t)self.d});
                 darray x({(py::ssize_t)y.shape(0), (py::ssize_t)self.M, (py::ssize_t)3});
                 cgp_error e{};
                 cgp_status st;
                 {
                     py::gil_scoped_release nogil;
                     st = cgp_region_model_decode(self.get(), y.data(), (size_t)y.shape(0), (size_t)y.shape(1),
                                                  x.mutable_data(), threads, &e);
                 }
                 check(st, e);
                 return x;
             },
             py::arg("features"), py::arg("threads") = 0)
        .def("decode_affine",
             [](const RegionModel &self) {
                 darray off({(py::ssize_t)(3 * self.M)});
                 darray J({(py::ssize_t)(3 * self.M), (py::ssize_t)self.d});
                 cgp_error e{};
                 check(cgp_region_model_decode_jacobian(self.get(), J.mutable_data(), off.mutable_data(), &e), e);
                 return py::make_tuple(off, J);
             })
        .def("augment",
             [](RegionModel &self, py::handle obj, double threshold) {
                 cgp_region_model *model = self.mutable_model("augment");  // raises with the GIL held
                 darray x = to_darray(obj, "frames");
                 require_shape(x, "frames", {-1, (py::ssize_t)self.M, 3});
                 iarray added({(py::ssize_t)self.R});
                 cgp_error e{};
                 cgp_status st;
                 {
                     py::gil_scoped_release nogil;
                     st = cgp_region_model_augment(model, x.data(), (size_t)x.shape(0), (size_t)x.shape(1),
                                                   threshold, added.mutable_data(), &e);
                 }
                 check(st, e);
                 self.refresh();
                 return added;
             },
             py::arg("frames"), py::arg("threshold"))
        .def("labels",
             [](const RegionModel &self) {
                 py::array_t<int32_t> lab({(py::ssize_t)self.d});
                 darray sc({(py::ssize_t)self.d});
                 cgp_error e{};
                 check(cgp_region_model_labels(self.get(), lab.mutable_data(), sc.mutable_data(), self.d, &e), e);
                 return py::make_tuple(lab, sc);
             })
        .def("set_labels",
             [](RegionModel &self, py::object labels, py::object scores) {
                 std::vector<int32_t> lab;
                 darray sc;
                 if (!labels.is_none()) {
                     iarray l = to_iarray(labels, "labels");
                     require_shape(l, "labels", {(py::ssize_t)self.d});
                     lab.resize(self.d);
                     for (size_t j = 0; j < self.d; ++j) {
                         int64_t v = l.data()[j];
                         lab[j] = (v == 0 || v == 1) ? (int32_t)v : -1;
                     }
                 }
                 if (!scores.is_none()) {
                     sc = to_darray(scores, "scores");
                     require_shape(sc, "scores", {(py::ssize_t)self.d});
                 }
                 cgp_error e{};
                 cgp_region_model *model = self.mutable_model("set_labels");
                 check(cgp_region_model_set_labels(model, labels.is_none() ? nullptr : lab.data(),
                                                   scores.is_none() ? nullptr : sc.data(), self.d, &e),
                       e);
             },
             py::arg("labels") = py::none(), py::arg("scores") = py::none())
        .def("region_info",
             [](const RegionModel &self, size_t r) {
                 cgp_region_info info{};
                 cgp_error e{};
                 check(cgp_region_model_region(self.get(), r, &info, &e), e);
                 py::dict d;
                 d["n_markers"] = info.n_markers;
                 d["n_components"] = info.n_components;
                 d["n_fitted"] = info.n_fitted;
                 d["feature_offset"] = info.feature_offset;
                 d["total_variance"] = info.total_variance;
                 d["explained_variance"] = info.explained_variance;
                 d["ica_iterations"] = info.ica_iterations;
                 d["ica_converged"] = (bool)info.ica_converged;
                 return d;
             },
             py::arg("region"))
        .def("marker_regions",
             [](const RegionModel &self) {
                 iarray out({(py::ssize_t)self.M});
                 cgp_error e{};
                 check(cgp_region_model_regions(self.get(), out.mutable_data(), self.M, nullptr, 0, &e), e);
                 return out;
             })
        .def("feature_regions",
             [](const RegionModel &self) {
                 iarray out({(py::ssize_t)self.d});
                 cgp_error e{};
                 check(cgp_region_model_regions(self.get(), nullptr, 0, out.mutable_data(), self.d, &e), e);
                 return out;
             })
        .def("metadata",
             [](const RegionModel &self) {
                 const char *data = nullptr;
                 size_t size = 0;
                 cgp_error e{};
                 check(cgp_region_model_metadata(self.get(), &data, &size, &e), e);
                 return py::bytes(data, size);
             })
        .def("set_metadata",
             [](RegionModel &self, py::bytes data) {
                 std::string s = data;
                 cgp_error e{};
                 check(cgp_region_model_set_metadata(self.mutable_model("set_metadata"), s.data(), s.size(), &e), e);
             },
             py::arg("data"));
}

}  // namespace cgp_py
