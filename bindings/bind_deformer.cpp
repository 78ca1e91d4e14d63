// cgp._cgp.Deformer: thin wrapper over the cgp_deformer C ABI (deformer.c). cgp.ThinShellDeformer is the
// Pythonic class on top (python/cgp/deformer.py).
#include "common.hpp"

#include <cstring>
#include <mutex>
#include <string>

namespace cgp_py {

namespace {

using deformer_ptr = unique_handle<cgp_deformer, cgp_deformer_destroy>;

// The C deformer is one-thread-at-a-time (it owns its workspaces); the GIL is released during calls, so a
// mutex serialises calls from several Python threads on the same object.
struct Deformer {
    deformer_ptr d;
    size_t n = 0, h = 0;
    handle_mutex mu;
};

// A caller-supplied output array: C-contiguous, writable, float32 or float64, of the given shape.
// Returns 32 or 64.
int check_out(const py::array &out, const char *name, std::initializer_list<py::ssize_t> shape) {
    if (!(out.flags() & py::array::c_style)) value_error(std::string(name) + " must be C-contiguous");
    if (!out.writeable()) value_error(std::string(name) + " must be writable");
    int bits = 0;
    if (out.dtype().is(py::dtype::of<double>())) bits = 64;
    else if (out.dtype().is(py::dtype::of<float>())) bits = 32;
    else type_error(std::string(name) + " must have dtype float32 or float64");
    require_shape(out, name, shape);
    return bits;
}

py::array deform(Deformer &self, const py::handle &P_obj, const py::object &out_obj) {
    const py::ssize_t n = (py::ssize_t)self.n, h = (py::ssize_t)self.h;
    py::array out;
    if (out_obj.is_none()) out = py::array_t<double>({n, (py::ssize_t)3});
    else {
        if (!py::isinstance<py::array>(out_obj)) type_error("out must be a numpy array");
        out = py::reinterpret_borrow<py::array>(out_obj);
    }
    int bits = check_out(out, "out", {n, 3});
    cgp_error err{};
    cgp_status s;
    if (bits == 32) {
        farray P = to_farray(P_obj, "handle_positions");
        require_shape(P, "handle_positions", {h, 3});
        float *o = static_cast<float *>(out.mutable_data());
        refuse_reentry(self.mu, "Deformer");
        py::gil_scoped_release nogil;
        handle_lock lock(self.mu);
        s = cgp_deformer_deform_f32(self.d.get(), P.data(), o, &err);
    } else {
        darray P = to_darray(P_obj, "handle_positions");
        require_shape(P, "handle_positions", {h, 3});
        double *o = static_cast<double *>(out.mutable_data());
        refuse_reentry(self.mu, "Deformer");
        py::gil_scoped_release nogil;
        handle_lock lock(self.mu);
        s = cgp_deformer_deform(self.d.get(), P.data(), o, &err);
    }
    check(s, err);
    return out;
}

py::array deform_batch(Deformer &self, const py::handle &H_obj, const py::object &out_obj, int threads,
                       bool f32, const py::object &progress) {
    PyProgress pp{progress, std::nullopt};
    const cgp_progress_fn pfn = PyProgress::fn_of(progress);
    const py::ssize_t n = (py::ssize_t)self.n, h = (py::ssize_t)self.h;
    if (threads < 0) value_error("threads must be >= 0");
    py::array probe = py::array::ensure(H_obj);
    if (!probe) {
        PyErr_Clear();
        type_error("H must be a float array");
    }
    if (probe.ndim() != 3) require_shape(probe, "H", {-1, h, 3});
    const py::ssize_t F = probe.shape(0);
    py::array out;
    if (out_obj.is_none()) {
        if (f32) out = py::array_t<float>({F, n, (py::ssize_t)3});
        else out = py::array_t<double>({F, n, (py::ssize_t)3});
    } else {
        if (!py::isinstance<py::array>(out_obj)) type_error("out must be a numpy array");
        out = py::reinterpret_borrow<py::array>(out_obj);
    }
    int bits = check_out(out, "out", {F, n, 3});
    cgp_error err{};
    cgp_status s;
    if (bits == 32) {
        farray H = to_farray(H_obj, "H");
        require_shape(H, "H", {F, h, 3});
        float *o = static_cast<float *>(out.mutable_data());
        refuse_reentry(self.mu, "Deformer");
        py::gil_scoped_release nogil;
        handle_lock lock(self.mu);
        cgp_deformer_set_progress(self.d.get(), pfn, &pp, nullptr);
        s = cgp_deformer_deform_batch_f32(self.d.get(), (size_t)F, H.data(), o, threads, &err);
        cgp_deformer_set_progress(self.d.get(), nullptr, nullptr, nullptr);
    } else {
        darray H = to_darray(H_obj, "H");
        require_shape(H, "H", {F, h, 3});
        double *o = static_cast<double *>(out.mutable_data());
        refuse_reentry(self.mu, "Deformer");
        py::gil_scoped_release nogil;
        handle_lock lock(self.mu);
        cgp_deformer_set_progress(self.d.get(), pfn, &pp, nullptr);
        s = cgp_deformer_deform_batch(self.d.get(), (size_t)F, H.data(), o, threads, &err);
        cgp_deformer_set_progress(self.d.get(), nullptr, nullptr, nullptr);
    }
    pp.rethrow();
    check(s, err);
    return out;
}

}  // namespace

cgp_deformer_opts deformer_opts(double stretch, double bend, int precision) {
    cgp_deformer_opts o = cgp_deformer_opts_default();
    o.stretch = stretch;
    o.bend = bend;
    o.precision = precision;
    return o;
}

void bind_deformer(py::module_ &m) {
    py::class_<Deformer>(m, "Deformer", "Linear thin-shell deformer (C: cgp_deformer); use cgp.ThinShellDeformer.")
        .def(py::init([](const py::handle &V_obj, const py::handle &F_obj, const py::handle &h_obj, double stretch,
                         double bend, int mass, int mode, int precision, int factor, double degenerate_area_tol,
                         int threads) {
                 const mesh_arrays mesh = to_mesh_arrays(V_obj, "V", F_obj, "F", h_obj, "handles");
                 cgp_deformer_opts o = deformer_opts(stretch, bend, precision);
                 o.mass = mass;
                 o.mode = mode;
                 o.factor = factor;
                 o.degenerate_area_tol = degenerate_area_tol;
                 o.threads = threads;
                 cgp_deformer *d = nullptr;
                 cgp_error err{};
                 cgp_status s;
                 {
                     py::gil_scoped_release nogil;
                     s = cgp_deformer_create((size_t)mesh.vertices.shape(0), mesh.vertices.data(),
                                             (size_t)mesh.faces.shape(0), mesh.faces.data(),
                                             (size_t)mesh.handles.shape(0), mesh.handles.data(), &o, &d, &err);
                 }
                 check(s, err);
                 auto self = new Deformer();
                 self->d.reset(d);
                 self->n = cgp_deformer_n_vertices(d);
                 self->h = cgp_deformer_n_handles(d);
                 return self;
             }),
             py::arg("V"), py::arg("F"), py::arg("handles"), py::arg("stretch") = 1.0, py::arg("bend") = 1.0,
             py::arg("mass") = 0, py::arg("mode") = 0, py::arg("precision") = 0, py::arg("factor") = 0,
             py::arg("degenerate_area_tol") = -1.0, py::arg("threads") = 0)
        .def("deform", &deform, py::arg("handle_positions"), py::arg("out") = py::none(),
             "One frame: (h,3) handle positions -> (n,3) vertices (float64, or the dtype of `out`).")
        .def("deform_batch", &deform_batch, py::arg("H"), py::arg("out") = py::none(), py::arg("threads") = 0,
             py::arg("float32") = false, py::arg("progress") = py::none(),
             "Frames (F,h,3) -> (F,n,3). progress(fraction) between blocks of 256 frames; a true return or an "
             "exception stops (CancelledError / the exception), frames after the last finished block untouched.")
        .def_property_readonly("n_vertices", [](const Deformer &s) { return s.n; })
        .def_property_readonly("n_handles", [](const Deformer &s) { return s.h; })
        .def_property_readonly("mode", [](const Deformer &s) { return cgp_deformer_mode_in_use(s.d.get()); })
        .def_property_readonly("precision",
                               [](const Deformer &s) { return cgp_deformer_precision_in_use(s.d.get()); })
        .def_property_readonly("dropped_faces",
                               [](const Deformer &s) { return cgp_deformer_dropped_faces(s.d.get()); })
        .def_property_readonly("handles",
                               [](const Deformer &s) {
                                   py::array_t<int64_t> out((py::ssize_t)s.h);
                                   cgp_error err{};
                                   check(cgp_deformer_handles(s.d.get(), out.mutable_data(), &err), err);
                                   return out;
                               })
        .def_property_readonly("basis",
                               [](const Deformer &s) -> py::object {
                                   py::ssize_t n = (py::ssize_t)s.n, h = (py::ssize_t)s.h;
                                   if (cgp_deformer_mode_in_use(s.d.get()) != CGP_DEFORMER_MODE_BASIS)
                                       return py::none();
                                   cgp_error err{};
                                   if (cgp_deformer_precision_in_use(s.d.get()) != CGP_DEFORMER_FLOAT64) { /* float16: exact in float32 */
                                       py::array_t<float> out({n, h});
                                       check(cgp_deformer_basis_f32(s.d.get(), out.mutable_data(), &err), err);
                                       return out;
                                   }
                                   py::array_t<double> out({n, h});
                                   check(cgp_deformer_basis(s.d.get(), out.mutable_data(), &err), err);
                                   return out;
                               })
        .def_property_readonly("info", [](const Deformer &s) {
            cgp_deformer_info i;
            cgp_error err{};
            check(cgp_deformer_info_get(s.d.get(), &i, &err), err);
            py::dict d;
            d["laplacian_seconds"] = i.laplacian_seconds;
            d["factor_seconds"] = i.factor_seconds;
            d["basis_seconds"] = i.basis_seconds;
            d["factor_nnz"] = i.factor_nnz;
            d["factor_bytes"] = i.factor_bytes;
            d["basis_bytes"] = i.basis_bytes;
            d["total_bytes"] = i.total_bytes;
            d["supernodal"] = (bool)i.supernodal;
            return d;
        });
}

}  // namespace cgp_py
