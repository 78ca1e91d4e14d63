// cgp._cgp.Style: thin wrapper over the style section of cgp.h (the Pythonic class is cgp.StyleModel).
#include "common.hpp"

#include <cstdio>
#include <cstring>
#include <string>
#include <vector>

namespace cgp_py {

py::object region_model_view_object(const cgp_region_model *model); // bind_region_model.cpp
py::object gp_view_object(const cgp_gp *gp);                        // bind_gp.cpp

namespace {
using style_handle = unique_handle<cgp_style, cgp_style_destroy>;

struct Style {
    style_handle h;
    explicit Style(cgp_style *p) : h(p) {}
    const cgp_style *get() const { return h.get(); }
    size_t d() const {
        size_t M = 0, R = 0, dd = 0;
        cgp_error e{};
        check(cgp_region_model_shape(cgp_style_region_model(get()), &M, &R, &dd, &e), e);
        return dd;
    }
};
}  // namespace

void bind_style(py::module_ &m) {
    py::class_<Style>(m, "Style", "cgp_style handle (use cgp.StyleModel)")
        .def_static(
            "create",
            [](py::handle model, py::handle gp, py::handle neutral_obj, const std::string &layout_json, double fps,
               py::object guard_obj, py::object source_obj, py::object key_frames_obj, py::object key_markers_obj,
               py::object weight_gp_obj, int weight_space, double weight_prior, int weight_model,
               double weight_gain_floor, py::object weight_inputs_obj, py::object weight_loadings_obj) {
                const cgp_region_model *rm = region_model_handle_of(model, "region_model");
                const cgp_gp *g = gp_handle_of(gp, "gp");
                darray neutral = to_darray(neutral_obj, "source_neutral");
                require_shape(neutral, "source_neutral", {-1, 3});
                cgp_style_opts o = cgp_style_opts_default();
                if (!guard_obj.is_none()) o.guard_enabled = guard_obj.cast<bool>() ? 1 : 0; // None: the C default
                darray source;
                if (!source_obj.is_none()) {
                    source = to_darray(source_obj, "source_features");
                    require_shape(source, "source_features", {-1, -1});
                    o.source_features = source.data();
                    o.n_source_frames = (size_t)source.shape(0);
                    size_t dm = 0;
                    cgp_error e0{};
                    check(cgp_region_model_shape(rm, nullptr, nullptr, &dm, &e0), e0);
                    if ((size_t)source.shape(1) != dm)
                        value_error("source_features must have " + std::to_string(dm) +
                                              " columns (the model's features), got " +
                                              std::to_string(source.shape(1)));
                }
                iarray key_frames;
                darray key_markers;
                if (!key_frames_obj.is_none()) {
                    key_frames = to_iarray(key_frames_obj, "key_frames");
                    key_markers = to_darray(key_markers_obj, "key_markers");
                    require_shape(key_frames, "key_frames", {-1});
                    require_shape(key_markers, "key_markers", {key_frames.shape(0), neutral.shape(0), 3});
                    o.key_frames = key_frames.data();
                    o.key_markers = key_markers.data();
                    o.n_key_frames = (size_t)key_frames.shape(0);
                }
                if (!weight_gp_obj.is_none()) o.weight_gp = gp_handle_of(weight_gp_obj, "weight_gp");
                o.weight_space = weight_space;
                o.weight_prior = weight_prior;
                o.weight_model = weight_model;
                o.weight_gain_floor = weight_gain_floor;
                iarray inputs64;
                std::vector<uint32_t> inputs;
                darray loadings;
                if (!weight_inputs_obj.is_none()) { // the LOWRANK models' inputs and loadings (K, rank)
                    inputs64 = to_iarray(weight_inputs_obj, "weight_inputs");
                    require_shape(inputs64, "weight_inputs", {-1});
                    for (py::ssize_t j = 0; j < inputs64.shape(0); ++j) {
                        const int64_t v = inputs64.at(j);
                        if (v < 0 || v > (int64_t)UINT32_MAX) value_error("weight_inputs must be shape indices >= 0");
                        inputs.push_back((uint32_t)v);
                    }
                    loadings = to_darray(weight_loadings_obj, "weight_loadings");
                    require_shape(loadings, "weight_loadings", {-1, -1});
                    o.weight_inputs = inputs.data();
                    o.weight_n_inputs = inputs.size();
                    o.weight_loadings = loadings.data();
                    o.weight_n_shapes = (size_t)loadings.shape(0);
                }
                cgp_style *out = nullptr;
                cgp_error e{};
                cgp_status st;
                {
                    py::gil_scoped_release nogil;
                    st = cgp_style_create(rm, g, (size_t)neutral.shape(0), neutral.data(), layout_json.c_str(), fps,
                                          &o, &out, &e);
                }
                check(st, e);
                return new Style(out);
            },
            py::arg("region_model"), py::arg("gp"), py::arg("source_neutral"), py::arg("layout_json"),
            py::arg("fps"), py::arg("guard_enabled") = py::none(), py::arg("source_features") = py::none(),
            py::arg("key_frames") = py::none(), py::arg("key_markers") = py::none(),
            py::arg("weight_gp") = py::none(), py::arg("weight_space") = CGP_WEIGHT_SPACE_MARKERS,
            py::arg("weight_prior") = CGP_WEIGHT_PRIOR_DEFAULT, py::arg("weight_model") = CGP_WEIGHT_MODEL_ADDITIVE,
            py::arg("weight_gain_floor") = CGP_WEIGHT_GAIN_FLOOR_DEFAULT, py::arg("weight_inputs") = py::none(),
            py::arg("weight_loadings") = py::none())
        .def_static(
            "load",
            [](const std::string &path) {
                cgp_style *out = nullptr;
                const char *cpath = c_path(path);
                cgp_error e{};
                cgp_status st;
                {
                    py::gil_scoped_release nogil;
                    st = cgp_style_load(cpath, nullptr, &out, &e);
                }
                check(st, e);
                return new Style(out);
            },
            py::arg("path"))
        .def_static(
            "from_bytes",
            [](py::bytes data) {
                std::string s = data;
                cgp_style *out = nullptr;
                cgp_error e{};
                cgp_status st;
                {
                    py::gil_scoped_release nogil;
                    st = cgp_style_load_memory(s.data(), s.size(), nullptr, &out, &e);
                }
                check(st, e);
                return new Style(out);
            },
            py::arg("data"))
        .def(
            "save",
            [](const Style &s, const std::string &path) {
                const char *cpath = c_path(path);
                cgp_error e{};
                cgp_status st;
                {
                    py::gil_scoped_release nogil;
                    st = cgp_style_save(s.get(), cpath, &e);
                }
                check(st, e);
            },
            py::arg("path"))
        .def("to_bytes",
             [](const Style &s) {
                 unsigned char *data = nullptr;
                 size_t size = 0;
                 cgp_error e{};
                 check(cgp_style_save_memory(s.get(), &data, &size, &e), e);
                 py::bytes b(reinterpret_cast<const char *>(data), size);
                 cgp_style_free_buffer(s.get(), data);
                 return b;
             })
        .def(
            "save_region_model",
            [](const Style &s, const std::string &path) {
                const char *cpath = c_path(path);
                cgp_error e{};
                check(cgp_region_model_save(cgp_style_region_model(s.get()), cpath, &e), e);
            },
            py::arg("path"), "Writes the style's region model as a stand-alone 'REGM' file (for cgp.RegionModel.load).")
        .def_property_readonly("n_markers", [](const Style &s) { return cgp_style_n_markers(s.get()); })
        .def_property_readonly("n_features", [](const Style &s) { return s.d(); })
        .def_property_readonly("fps", [](const Style &s) { return cgp_style_fps(s.get()); })
        .def_property_readonly("guard_enabled", [](const Style &s) { return cgp_style_guard_enabled(s.get()) != 0; })
        .def_property_readonly("layout_json", [](const Style &s) { return std::string(cgp_style_layout_json(s.get())); })
        .def_property_readonly("source_neutral",
                               [](const Style &s) {
                                   size_t M = cgp_style_n_markers(s.get());
                                   py::array_t<double> a({(py::ssize_t)M, (py::ssize_t)3});
                                   std::memcpy(a.mutable_data(), cgp_style_source_neutral(s.get()),
                                               3 * M * sizeof(double));
                                   return a;
                               })
        // Read-only views of the style's own region model and GP (cgp_style_region_model / cgp_style_gp: borrowed,
        // not copied); keep_alive<0, 1> keeps this Style alive as long as a view is, the pointers' lifetime.
        .def("region_model_view",
             [](const Style &s) { return region_model_view_object(cgp_style_region_model(s.get())); },
             py::keep_alive<0, 1>())
        .def("gp_view", [](const Style &s) { return gp_view_object(cgp_style_gp(s.get())); }, py::keep_alive<0, 1>())
        // The weight-space model (issue 15): a borrowed view of its GP (None without one), its space and prior.
        .def("weight_gp_view",
             [](const Style &s) -> py::object {
                 const cgp_gp *g = cgp_style_weight_gp(s.get());
                 return g ? gp_view_object(g) : py::none();
             },
             py::keep_alive<0, 1>())
        .def_property_readonly("weight_space", [](const Style &s) { return cgp_style_weight_space(s.get()); })
        .def_property_readonly("weight_prior", [](const Style &s) { return cgp_style_weight_prior(s.get()); })
        .def_property_readonly("weight_model", [](const Style &s) { return cgp_style_weight_model(s.get()); })
        .def_property_readonly("weight_gain_floor",
                               [](const Style &s) { return cgp_style_weight_gain_floor(s.get()); })
        // the LOWRANK models' input shapes (d,) and loadings (K, rank); None for the other models
        .def_property_readonly("weight_inputs",
                               [](const Style &s) -> py::object {
                                   size_t n = 0;
                                   const uint32_t *p = cgp_style_weight_inputs(s.get(), &n);
                                   if (!p) return py::none();
                                   py::array_t<int64_t> out((py::ssize_t)n);
                                   for (size_t j = 0; j < n; ++j) out.mutable_at((py::ssize_t)j) = p[j];
                                   return out;
                               })
        .def_property_readonly("weight_loadings", [](const Style &s) -> py::object {
            size_t K = 0, r = 0;
            const double *p = cgp_style_weight_loadings(s.get(), &K, &r);
            if (!p) return py::none();
            py::array_t<double> out({(py::ssize_t)K, (py::ssize_t)r});
            std::memcpy(out.mutable_data(), p, K * r * sizeof(double));
            return out;
        })
        .def_property_readonly("n_source_frames", [](const Style &s) { return cgp_style_n_source_frames(s.get()); })
        // The key frames learnt from (copies): frame indices (K,) and their edited markers (K, M, 3).
        .def_property_readonly("key_frames",
                               [](const Style &s) {
                                   size_t K = cgp_style_n_key_frames(s.get());
                                   py::array_t<int64_t> out((py::ssize_t)K);
                                   if (K) std::memcpy(out.mutable_data(), cgp_style_key_frames(s.get()),
                                                      K * sizeof(int64_t));
                                   return out;
                               })
        .def_property_readonly("key_markers",
                               [](const Style &s) {
                                   size_t K = cgp_style_n_key_frames(s.get()), M = cgp_style_n_markers(s.get());
                                   py::array_t<double> out({(py::ssize_t)K, (py::ssize_t)M, (py::ssize_t)3});
                                   if (K) std::memcpy(out.mutable_data(), cgp_style_key_markers(s.get()),
                                                      K * M * 3 * sizeof(double));
                                   return out;
                               })
        .def_property_readonly("gp_mean_edit",
                               [](const Style &s) {
                                   const cgp_gp *g = cgp_style_gp(s.get());
                                   py::array_t<double> out((py::ssize_t)cgp_gp_d_out(g));
                                   cgp_error e{};
                                   check(cgp_gp_mean_edit(g, out.mutable_data(), cgp_gp_d_out(g), &e), e);
                                   return out;
                               })
        .def_property_readonly("gp_noise", [](const Style &s) { return cgp_gp_noise(cgp_style_gp(s.get())); })
        .def_property_readonly("gp_jitter", [](const Style &s) { return cgp_gp_jitter(cgp_style_gp(s.get())); })
        .def_property_readonly("gp_length_scale",
                               [](const Style &s) { return cgp_gp_length_scale(cgp_style_gp(s.get())); })
        .def_property_readonly("gp_train_inputs",
                               [](const Style &s) {
                                   const cgp_gp *g = cgp_style_gp(s.get());
                                   size_t n = cgp_gp_n(g), d = cgp_gp_d_in(g);
                                   py::array_t<double> out({(py::ssize_t)n, (py::ssize_t)d});
                                   std::memcpy(out.mutable_data(), cgp_gp_train_inputs(g), n * d * sizeof(double));
                                   return out;
                               })
        .def(
            "gp_predict",
            [](const Style &s, py::handle X_, int threads) {
                const cgp_gp *g = cgp_style_gp(s.get());
                darray X = to_darray(X_, "X");
                require_shape(X, "X", {-1, (py::ssize_t)cgp_gp_d_in(g)});
                py::ssize_t mm = X.shape(0);
                if (mm == 0) value_error("X must hold at least one frame");
                py::array_t<double> U({mm, (py::ssize_t)cgp_gp_d_out(g)}), V(mm);
                double *up = U.mutable_data(), *vp = V.mutable_data();
                cgp_error e{};
                cgp_status st;
                {
                    py::gil_scoped_release nogil;
                    st = cgp_gp_predict(g, (size_t)mm, X.data(), up, vp, threads, &e);
                }
                check(st, e);
                return py::make_tuple(U, V);
            },
            py::arg("X"), py::arg("threads") = 0);
}

}  // namespace cgp_py

namespace cgp_py {
// For bind_editor.cpp: the C style inside a cgp._cgp.Style.
const cgp_style *style_of(const py::handle &obj) {
    if (!py::isinstance<Style>(obj)) type_error("style must be a cgp._cgp.Style");
    return obj.cast<const Style &>().get();
}
}  // namespace cgp_py
