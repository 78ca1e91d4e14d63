// cgp._cgp.Face: thin wrapper over the face section of cgp.h (the Pythonic class is cgp.Face).
#include "common.hpp"

#include <string>

namespace cgp_py {

namespace {
using face_handle = unique_handle<cgp_face, cgp_face_destroy>;
struct Face {
    face_handle h;
    explicit Face(cgp_face *p) : h(p) {}
};
}  // namespace

const cgp_face *face_of(const py::handle &obj) {
    if (!py::isinstance<Face>(obj)) type_error("face must be a cgp.Face");
    const Face &f = obj.cast<const Face &>();
    if (!f.h) value_error("face holds no face");
    return f.h.get();
}

void bind_face(py::module_ &m) {
    py::class_<Face>(m, "Face", "cgp_face handle (use cgp.Face)")
        .def_static(
            "create",
            [](py::handle V_, py::handle F_, py::handle mv_, const std::string &layout_json, double stretch,
               double bend, int precision) {
                const mesh_arrays mesh = to_mesh_arrays(V_, "V", F_, "faces", mv_, "marker_vertices");
                const cgp_deformer_opts o = deformer_opts(stretch, bend, precision);
                cgp_face *out = nullptr;
                cgp_error e{};
                cgp_status st;
                {
                    py::gil_scoped_release nogil;
                    st = cgp_face_create((size_t)mesh.vertices.shape(0), mesh.vertices.data(),
                                         (size_t)mesh.faces.shape(0), mesh.faces.data(), (size_t)mesh.handles.shape(0),
                                         mesh.handles.data(), layout_json.c_str(), &o, &out, &e);
                }
                check(st, e);
                return new Face(out);
            },
            py::arg("V"), py::arg("faces"), py::arg("marker_vertices"), py::arg("layout_json") = "",
            py::arg("stretch") = 1.0, py::arg("bend") = 1.0, py::arg("precision") = 0)
        .def_static(
            "load",
            [](const std::string &path) {
                const char *cpath = c_path(path);
                cgp_face *out = nullptr;
                cgp_error e{};
                cgp_status st;
                {
                    py::gil_scoped_release nogil;
                    st = cgp_face_load(cpath, nullptr, &out, &e);
                }
                check(st, e);
                return new Face(out);
            },
            py::arg("path"))
        .def_static(
            "from_bytes",
            [](py::bytes data) {
                std::string s = data;
                cgp_face *out = nullptr;
                cgp_error e{};
                cgp_status st;
                {
                    py::gil_scoped_release nogil;
                    st = cgp_face_load_memory(s.data(), s.size(), nullptr, &out, &e);
                }
                check(st, e);
                return new Face(out);
            },
            py::arg("data"))
        .def(
            "save",
            [](const Face &f, const std::string &path) {
                const char *cpath = c_path(path);
                cgp_error e{};
                cgp_status st;
                {
                    py::gil_scoped_release nogil;
                    st = cgp_face_save(f.h.get(), cpath, &e);
                }
                check(st, e);
            },
            py::arg("path"))
        .def("to_bytes",
             [](const Face &f) {
                 unsigned char *data = nullptr;
                 size_t size = 0;
                 cgp_error e{};
                 check(cgp_face_save_memory(f.h.get(), &data, &size, &e), e);
                 py::bytes b(reinterpret_cast<const char *>(data), size);
                 cgp_face_free_buffer(f.h.get(), data);
                 return b;
             })
        .def(
            "check_mesh",
            [](const Face &f, py::handle V_, py::handle F_, py::handle mv_) {
                darray V = to_darray(V_, "V");
                require_shape(V, "V", {-1, 3});
                iarray F = to_iarray(F_, "faces");
                require_shape(F, "faces", {-1, 3});
                iarray mv = to_iarray(mv_, "marker_vertices");
                require_shape(mv, "marker_vertices", {(py::ssize_t)cgp_face_n_markers(f.h.get())});
                cgp_error e{};
                check(cgp_face_check_mesh(f.h.get(), (size_t)V.shape(0), V.data(), (size_t)F.shape(0), F.data(),
                                          mv.data(), &e),
                      e);
            },
            py::arg("V"), py::arg("faces"), py::arg("marker_vertices"))
        .def(
            "check_style",
            [](const Face &f, py::handle style) {
                cgp_error e{};
                check(cgp_face_check_style(f.h.get(), style_of(style), &e), e);
            },
            py::arg("style"))
        .def(
            "deform",
            [](Face &f, py::handle H_) {
                const size_t h = cgp_face_n_markers(f.h.get()), n = cgp_face_n_vertices(f.h.get());
                darray H = to_darray(H_, "handle_positions");
                require_shape(H, "handle_positions", {(py::ssize_t)h, 3});
                py::array_t<double> out({(py::ssize_t)n, (py::ssize_t)3});
                double *op = out.mutable_data();
                cgp_error e{};
                check(cgp_deformer_deform(cgp_face_deformer(f.h.get()), H.data(), op, &e), e);
                return out;
            },
            py::arg("handle_positions"))
        .def_property_readonly("n_vertices", [](const Face &f) { return cgp_face_n_vertices(f.h.get()); })
        .def_property_readonly("n_markers", [](const Face &f) { return cgp_face_n_markers(f.h.get()); })
        .def_property_readonly("n_faces", [](const Face &f) { return cgp_face_n_faces(f.h.get()); })
        .def_property_readonly("precision", [](const Face &f) { return cgp_face_precision(f.h.get()); })
        .def_property_readonly("layout_json", [](const Face &f) { return std::string(cgp_face_layout_json(f.h.get())); });
}

}  // namespace cgp_py
