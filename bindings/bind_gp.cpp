// cgp._cgp.GP: thin wrapper over the gp section of cgp.h (the Pythonic class is cgp.GaussianProcess).
#include "common.hpp"

#include <vector>

namespace cgp_py {

namespace {

using gp_handle = unique_handle<cgp_gp, cgp_gp_destroy>;

struct GP {
    gp_handle h;
    cgp_gp_opts opts;

    explicit GP(const cgp_gp_opts &o) : opts(o) {
        cgp_gp *p = nullptr;
        cgp_error err{};
        check(cgp_gp_create(&opts, &p, &err), err);
        h.reset(p);
    }

    // Wraps an existing handle (a copy: cgp_gp_copy), with the options it was made with.
    explicit GP(cgp_gp *p) : h(p) {
        cgp_error err{};
        check(cgp_gp_get_opts(p, &opts, &err), err);
    }

    // A read-only view of a GP another object owns (a style's; kept alive by py::keep_alive where the view
    // is made): every call but fit, which raises StateError.
    const cgp_gp *view = nullptr;
    struct borrowed {};
    GP(const cgp_gp *p, borrowed) : view(p) {
        cgp_error err{};
        check(cgp_gp_get_opts(p, &opts, &err), err);
    }

    const cgp_gp *get() const { return h ? h.get() : view; }

    void require_fitted() const {
        if (!cgp_gp_is_fitted(get())) {
            cgp_error err{};
            err.status = CGP_ERR_BAD_STATE;
            snprintf(err.msg, sizeof err.msg, "the GaussianProcess is not fitted: call fit(S, T) first");
            raise_error(err);
        }
    }

    // X as (m, d_in) rows; a 1-D X is one frame.
    darray frames(const py::handle &obj, const char *name, size_t d) const {
        darray a = to_darray(obj, name);
        if (a.ndim() == 1) a = a.reshape({(py::ssize_t)1, a.shape(0)});
        require_shape(a, name, {-1, (py::ssize_t)d});
        if (a.shape(0) == 0) value_error(std::string(name) + " must hold at least one frame, got shape (0, " +
                                         std::to_string(d) + ")");
        return a;
    }
};

}  // namespace

// The length-scales of a fitted GP (1 value, or d_in with ARD).
darray gp_lengthscales_array(const cgp_gp *g) {
    size_t nl = cgp_gp_n_lengthscales(g);
    darray out((py::ssize_t)nl);
    cgp_error err{};
    check(cgp_gp_lengthscales(g, out.mutable_data(), nl, &err), err);
    return out;
}

// For bind_style.cpp: a cgp._cgp.GP viewing `gp` (borrowed, read-only; the caller keeps the owner alive),
// e.g. a style's cgp_style_gp.
py::object gp_view_object(const cgp_gp *gp) {
    return py::cast(new GP(gp, GP::borrowed{}), py::return_value_policy::take_ownership);
}

const cgp_gp *gp_handle_of(const py::handle &obj, const char *arg) {
    if (!py::isinstance<GP>(obj))
        type_error(std::string(arg) + " must be a cgp._cgp.GP, got " +
                   std::string(py::str(py::type::of(obj).attr("__name__"))));
    const cgp_gp *g = obj.cast<const GP &>().get();
    if (g == nullptr) value_error(std::string(arg) + " holds no GP");
    return g;
}

void bind_gp(py::module_ &m) {
    m.def(
        "gp_kernel_matrix",
        [](const py::object &A_, const py::object &B_, const py::object &ell_, double magnitude, int kernel) {
            darray A = to_darray(A_, "A"), B = to_darray(B_, "B"), ell = to_darray(ell_, "lengthscales");
            if (A.ndim() != 2) value_error("A: expected a 2-D array (m, d)");
            if (B.ndim() != 2) value_error("B: expected a 2-D array (n, d)");
            if (A.shape(1) != B.shape(1))
                value_error("B: " + std::to_string(B.shape(1)) + " columns, A has " +
                                      std::to_string(A.shape(1)));
            if (ell.ndim() > 1) value_error("lengthscales: expected a scalar or a 1-D array");
            darray out({A.shape(0), B.shape(0)});
            cgp_error err;
            check(cgp_gp_kernel_matrix_ex(kernel, (size_t)A.shape(0), A.data(), (size_t)B.shape(0), B.data(),
                                          (size_t)A.shape(1), ell.data(), (size_t)ell.size(), magnitude,
                                          out.mutable_data(), (size_t)out.size(), &err),
                  err);
            return out;
        },
        py::arg("A"), py::arg("B"), py::arg("lengthscales"), py::arg("magnitude"), py::arg("kernel") = CGP_GP_KERNEL_SE,
        "cgp_gp_kernel_matrix_ex: the GP's kernel (CGP_GP_KERNEL_*) between the rows of A and B (C's exp)");
    m.def(
        "gp_median_distance",
        [](const py::object &X_) {
            darray X = to_darray(X_, "X");
            require_shape(X, "X", {-1, -1});
            double med = 0;
            cgp_error err{};
            cgp_status st;
            {
                py::gil_scoped_release nogil;
                st = cgp_gp_median_distance((size_t)X.shape(0), X.data(), (size_t)X.shape(1), nullptr, &med, &err);
            }
            check(st, err);
            return med;
        },
        py::arg("X"), "cgp_gp_median_distance: the median distance between the rows of X (1 when undefined)");
    py::class_<GP>(m, "GP", "cgp_gp handle (use cgp.GaussianProcess)")
        .def(py::init([](double noise, int mean, bool ard, bool learn_noise, int max_iter, int n_starts,
                         double min_lengthscale_rel, double max_jitter, double length_scale, int kernel) {
                 cgp_gp_opts o = cgp_gp_opts_default();
                 o.noise = noise;
                 o.length_scale = length_scale;
                 o.mean = (cgp_gp_mean)mean;
                 o.ard = ard;
                 o.learn_noise = learn_noise;
                 o.max_iter = max_iter;
                 o.n_starts = n_starts;
                 o.min_lengthscale_rel = min_lengthscale_rel;
                 o.max_jitter = max_jitter;
                 o.kernel = kernel;
                 return new GP(o);
             }),
             py::arg("noise"), py::arg("mean"), py::arg("ard"), py::arg("learn_noise"), py::arg("max_iter"),
             py::arg("n_starts"), py::arg("min_lengthscale_rel"), py::arg("max_jitter"), py::arg("length_scale") = 0.0,
             py::arg("kernel") = CGP_GP_KERNEL_SE)
        .def_property_readonly_static("default_noise", [](py::object) { return cgp_gp_opts_default().noise; })
        .def("n_theta", [](const GP &g, size_t d_in) { return cgp_gp_n_theta(g.get(), d_in); })
        .def("fit",
             [](GP &g, const py::object &S_, const py::object &T_, const py::object &theta_, bool optimize,
                const py::object &progress) {
                 const cgp_progress_fn pfn = PyProgress::fn_of(progress);
                 PyProgress pp{progress, std::nullopt};
                 if (!g.h) {
                     cgp_error e{};
                     e.status = CGP_ERR_BAD_STATE;
                     snprintf(e.msg, sizeof e.msg, "fit: this GP is a read-only view of a style's (fit a new one)");
                     raise_error(e);
                 }
                 darray S = to_darray(S_, "S"), T = to_darray(T_, "T");
                 require_shape(S, "S", {-1, -1});
                 require_shape(T, "T", {-1, -1});
                 if (S.shape(0) != T.shape(0))
                     value_error("S and T must have the same number of rows, got " + std::to_string(S.shape(0)) +
                                 " and " + std::to_string(T.shape(0)));
                 size_t n = (size_t)S.shape(0), d = (size_t)S.shape(1), dout = (size_t)T.shape(1);
                 darray th;
                 const double *thp = nullptr;
                 if (!theta_.is_none()) {
                     th = to_darray(theta_, "theta");
                     size_t nt = cgp_gp_n_theta(g.get(), d);
                     require_shape(th, "theta", {(py::ssize_t)nt});
                     thp = th.data();
                 }
                 cgp_error err{};
                 cgp_status st;
                 {
                     py::gil_scoped_release rel;
                     cgp_gp_set_progress(g.h.get(), pfn, &pp, nullptr);
                     st = cgp_gp_fit(g.h.get(), n, d, S.data(), dout, T.data(), thp, optimize ? 1 : 0, &err);
                     cgp_gp_set_progress(g.h.get(), nullptr, nullptr, nullptr);
                 }
                 pp.rethrow();
                 check(st, err);
             },
             py::arg("S"), py::arg("T"), py::arg("theta") = py::none(), py::arg("optimize") = true,
             py::arg("progress") = py::none())
        .def_property_readonly("is_view", [](const GP &g) { return !g.h; })
        // An owned copy (cgp_gp_copy), e.g. of a view, to keep or refit.
        .def("copy",
             [](const GP &g) {
                 cgp_gp *out = nullptr;
                 cgp_error e{};
                 check(cgp_gp_copy(g.get(), nullptr, &out, &e), e);
                 return new GP(out);
             })
        .def_property_readonly("fitted", [](const GP &g) { return cgp_gp_is_fitted(g.get()) != 0; })
        .def_property_readonly("n", [](const GP &g) { return cgp_gp_n(g.get()); })
        .def_property_readonly("d_in", [](const GP &g) { return cgp_gp_d_in(g.get()); })
        .def_property_readonly("d_out", [](const GP &g) { return cgp_gp_d_out(g.get()); })
        .def_property_readonly("noise", [](const GP &g) { return cgp_gp_noise(g.get()); })
        .def_property_readonly("jitter", [](const GP &g) { return cgp_gp_jitter(g.get()); })
        .def_property_readonly("length_scale", [](const GP &g) { return cgp_gp_length_scale(g.get()); })
        // theta by name (cgp_gp_lengthscales / cgp_gp_magnitude): nothing here decodes its layout
        .def_property_readonly("lengthscales",
                               [](const GP &g) {
                                   g.require_fitted();
                                   return gp_lengthscales_array(g.get());
                               })
        .def_property_readonly("magnitude", [](const GP &g) { return cgp_gp_magnitude(g.get()); })
        .def_property_readonly("is_ard", [](const GP &g) { return cgp_gp_is_ard(g.get()) != 0; })
        // the options the handle was made with (cgp_gp_get_opts), for cgp.GaussianProcess of a copied handle
        .def_property_readonly("options",
                               [](const GP &g) {
                                   py::dict d;
                                   d["noise"] = g.opts.noise;
                                   d["length_scale"] = g.opts.length_scale;
                                   d["mean"] = (int)g.opts.mean;
                                   d["ard"] = g.opts.ard != 0;
                                   d["learn_noise"] = g.opts.learn_noise != 0;
                                   d["max_iter"] = g.opts.max_iter;
                                   d["n_starts"] = g.opts.n_starts;
                                   d["min_lengthscale_rel"] = g.opts.min_lengthscale_rel;
                                   d["max_jitter"] = g.opts.max_jitter;
                                   d["kernel"] = g.opts.kernel;
                                   return d;
                               })
        .def_property_readonly("theta",
                               [](const GP &g) {
                                   g.require_fitted();
                                   size_t nt = cgp_gp_n_theta(g.get(), cgp_gp_d_in(g.get()));
                                   darray out((py::ssize_t)nt);
                                   cgp_error err{};
                                   check(cgp_gp_get_theta(g.get(), out.mutable_data(), nt, &err), err);
                                   return out;
                               })
        .def_property_readonly("train_inputs",
                               [](const GP &g) {
                                   g.require_fitted();
                                   size_t n = cgp_gp_n(g.get()), d = cgp_gp_d_in(g.get());
                                   darray out({(py::ssize_t)n, (py::ssize_t)d});
                                   std::copy(cgp_gp_train_inputs(g.get()), cgp_gp_train_inputs(g.get()) + n * d,
                                             out.mutable_data());
                                   return out;
                               })
        .def("mean_edit",
             [](const GP &g) {
                 g.require_fitted();
                 darray out({(py::ssize_t)cgp_gp_d_out(g.get())});
                 cgp_error err;
                 check(cgp_gp_mean_edit(g.get(), out.mutable_data(), (size_t)out.shape(0), &err), err);
                 return out;
             })
        .def("loo_residuals",
             [](const GP &g) {
                 g.require_fitted();
                 darray out({(py::ssize_t)cgp_gp_n(g.get()), (py::ssize_t)cgp_gp_d_out(g.get())});
                 cgp_error err;
                 check(cgp_gp_loo_residuals(g.get(), out.mutable_data(), (size_t)out.size(), &err), err);
                 return out;
             })
        .def("nlml",
             [](const GP &g, const py::object &theta_, bool want_grad) -> py::object {
                 g.require_fitted();
                 size_t nt = cgp_gp_n_theta(g.get(), cgp_gp_d_in(g.get()));
                 darray th;
                 const double *thp = nullptr;
                 if (!theta_.is_none()) {
                     th = to_darray(theta_, "theta");
                     require_shape(th, "theta", {(py::ssize_t)nt});
                     thp = th.data();
                 }
                 double v = 0;
                 darray grad((py::ssize_t)nt);
                 double *gp_ = want_grad ? grad.mutable_data() : nullptr;
                 cgp_error err{};
                 cgp_status st;
                 {
                     py::gil_scoped_release rel;
                     st = cgp_gp_nlml(g.get(), thp, &v, gp_, &err);
                 }
                 check(st, err);
                 if (want_grad) return py::make_tuple(v, grad);
                 return py::float_(v);
             },
             py::arg("theta") = py::none(), py::arg("grad") = false)
        .def("predict",
             [](const GP &g, const py::object &X_, int threads) {
                 g.require_fitted();
                 darray X = g.frames(X_, "X", cgp_gp_d_in(g.get()));
                 size_t mm = (size_t)X.shape(0), dout = cgp_gp_d_out(g.get());
                 darray U({(py::ssize_t)mm, (py::ssize_t)dout});
                 darray V((py::ssize_t)mm);
                 double *up = U.mutable_data(), *vp = V.mutable_data();
                 cgp_error err{};
                 cgp_status st;
                 {
                     py::gil_scoped_release rel;
                     st = cgp_gp_predict(g.get(), mm, X.data(), up, vp, threads, &err);
                 }
                 check(st, err);
                 return py::make_tuple(U, V);
             },
             py::arg("X"), py::arg("threads") = 0)
        .def("neg_log_prob",
             [](const GP &g, const py::object &Y_, const py::object &X_, bool want_grad, int threads) -> py::object {
                 g.require_fitted();
                 darray X = g.frames(X_, "X", cgp_gp_d_in(g.get()));
                 darray Y = g.frames(Y_, "Y", cgp_gp_d_out(g.get()));
                 if (X.shape(0) != Y.shape(0))
                     value_error("Y and X must have the same number of frames, got " + std::to_string(Y.shape(0)) +
                                 " and " + std::to_string(X.shape(0)));
                 size_t mm = (size_t)X.shape(0), dout = cgp_gp_d_out(g.get());
                 darray out((py::ssize_t)mm);
                 darray G(want_grad ? std::vector<py::ssize_t>{(py::ssize_t)mm, (py::ssize_t)dout}
                                    : std::vector<py::ssize_t>{0, 0});
                 double *op = out.mutable_data(), *gp_ = want_grad ? G.mutable_data() : nullptr;
                 cgp_error err{};
                 cgp_status st;
                 {
                     py::gil_scoped_release rel;
                     st = cgp_gp_neg_log_prob(g.get(), mm, Y.data(), X.data(), op, gp_, threads, &err);
                 }
                 check(st, err);
                 if (want_grad) return py::make_tuple(out, G);
                 return std::move(out);
             },
             py::arg("Y"), py::arg("X"), py::arg("grad") = false, py::arg("threads") = 0);
}

}  // namespace cgp_py
