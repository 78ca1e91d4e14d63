// cgp._cgp.InverseRig: thin wrapper over the rig section of cgp.h (the Pythonic class is cgp.Rig).
#include "common.hpp"

#include <mutex>

#include <string>
#include <vector>

namespace cgp_py {

namespace {

using rig_handle = unique_handle<cgp_rig, cgp_rig_destroy>;
using rig_scratch_handle = unique_handle<cgp_rig_scratch, cgp_rig_scratch_destroy>;

struct InverseRig {
    rig_handle h;
    rig_scratch_handle scratch; // for solve_frame (the object is used under the GIL's one-caller rule below)
    size_t K = 0, M = 0;
    // The sequence solves set the handle's progress callback for their call, so they run one at a time on a
    // rig (each is threaded inside); shared_ptr keeps the struct movable.
    std::shared_ptr<handle_mutex> seq = std::make_shared<handle_mutex>();
};

cgp_rig_solve_opts solve_opts(double smooth, double sparsity, int max_iterations) {
    cgp_rig_solve_opts o = cgp_rig_solve_opts_default();
    o.smooth = smooth;
    o.sparsity = sparsity;
    o.max_iterations = max_iterations;
    return o;
}

}  // namespace

py::dict rig_reports_dict(const std::vector<cgp_rig_report> &r) {
    py::ssize_t F = (py::ssize_t)r.size();
    py::array_t<double> res(F);
    py::array_t<int> it(F), nf(F), nl(F), nu(F);
    for (py::ssize_t f = 0; f < F; ++f) {
        const cgp_rig_report &x = r[(size_t)f];
        res.mutable_at(f) = x.residual;
        it.mutable_at(f) = x.iterations;
        nf.mutable_at(f) = x.n_free;
        nl.mutable_at(f) = x.n_lower;
        nu.mutable_at(f) = x.n_upper;
    }
    py::dict d;
    d["rig_residual"] = res;
    d["rig_iterations"] = it;
    d["rig_free"] = nf;
    d["rig_lower"] = nl;
    d["rig_upper"] = nu;
    return d;
}

const cgp_rig *rig_handle_of(const py::handle &obj, const char *arg) {
    if (!py::isinstance<InverseRig>(obj)) type_error(std::string(arg) + " must be a cgp._cgp.InverseRig");
    const InverseRig &r = obj.cast<const InverseRig &>();
    if (!r.h) value_error(std::string(arg) + " holds no rig");
    return r.h.get();
}

// A sequence solve of rig r (solve: fills F x K weights and F reports) with the GIL released, under the rig's
// per-object lock because the progress callback lives on the C handle, set for this call only; then raises
// what the callback raised, else the C error. pfn: PyProgress::fn_of(progress), checked by the caller first.
template <class Solve>
static py::tuple solve_sequence_call(const InverseRig &r, py::ssize_t F, cgp_progress_fn pfn, const py::object &progress,
                                     Solve solve) {
    PyProgress pp{progress, std::nullopt};
    py::array_t<double> W({F, (py::ssize_t)r.K});
    std::vector<cgp_rig_report> reps((size_t)F);
    double *wp = W.mutable_data();
    cgp_error e{};
    cgp_status st;
    refuse_reentry(*r.seq, "InverseRig");
    {
        py::gil_scoped_release nogil;
        handle_lock lock(*r.seq);
        cgp_rig_set_progress(r.h.get(), pfn, &pp, nullptr);
        st = solve(wp, reps.data(), &e);
        cgp_rig_set_progress(r.h.get(), nullptr, nullptr, nullptr);
    }
    pp.rethrow();
    check(st, e);
    return py::make_tuple(W, rig_reports_dict(reps));
}

void bind_rig(py::module_ &m) {
    py::class_<InverseRig>(m, "InverseRig", "cgp_rig handle (use cgp.Rig.solve_weights)")
        .def(py::init([](py::handle deltas_, py::handle neutral_, py::handle lower_, py::handle upper_, int threads) {
                 darray D = to_darray(deltas_, "deltas");
                 require_shape(D, "deltas", {-1, -1, 3});
                 py::ssize_t K = D.shape(0), M = D.shape(1);
                 darray n = to_darray(neutral_, "neutral");
                 require_shape(n, "neutral", {M, 3});
                 darray lo = to_darray(lower_, "lower"), hi = to_darray(upper_, "upper");
                 require_shape(lo, "lower", {K});
                 require_shape(hi, "upper", {K});
                 cgp_rig_opts o = cgp_rig_opts_default();
                 o.threads = threads;
                 cgp_rig *out = nullptr;
                 cgp_rig_scratch *s = nullptr;
                 cgp_error e{};
                 cgp_status st;
                 {
                     py::gil_scoped_release nogil;
                     st = cgp_rig_create((size_t)K, (size_t)M, D.data(), n.data(), lo.data(), hi.data(), &o, &out, &e);
                 }
                 check(st, e);
                 auto *r = new InverseRig();
                 r->h.reset(out);
                 check(cgp_rig_scratch_create(out, &s, &e), e);
                 r->scratch.reset(s);
                 r->K = (size_t)K;
                 r->M = (size_t)M;
                 return r;
             }),
             py::arg("deltas"), py::arg("neutral"), py::arg("lower"), py::arg("upper"), py::arg("threads") = 0)
        .def_property_readonly("n_shapes", [](const InverseRig &r) { return r.K; })
        .def_property_readonly("n_markers", [](const InverseRig &r) { return r.M; })
        .def_property_readonly("scale", [](const InverseRig &r) { return cgp_rig_scale(r.h.get()); })
        .def_property_readonly("regularisation", [](const InverseRig &r) { return cgp_rig_regularisation(r.h.get()); })
        .def_property_readonly("dependent",
                               [](const InverseRig &r) {
                                   size_t n = cgp_rig_dependent(r.h.get(), nullptr, 0);
                                   std::vector<size_t> idx(n);
                                   cgp_rig_dependent(r.h.get(), idx.data(), n);
                                   return idx;
                               })
        .def(
            "markers",
            [](const InverseRig &r, py::handle W_) {
                darray W = to_darray(W_, "weights");
                require_shape(W, "weights", {-1, (py::ssize_t)r.K});
                py::array_t<double> out({W.shape(0), (py::ssize_t)r.M, (py::ssize_t)3});
                double *op = out.mutable_data();
                cgp_error e{};
                cgp_status st;
                {
                    py::gil_scoped_release nogil;
                    st = cgp_rig_markers(r.h.get(), (size_t)W.shape(0), W.data(), op, &e);
                }
                check(st, e);
                return out;
            },
            py::arg("weights"))
        .def(
            "solve",
            [](const InverseRig &r, py::handle markers_, double smooth, double sparsity, int max_iterations,
               int threads, py::object progress) {
                const cgp_progress_fn pfn = PyProgress::fn_of(progress);
                darray x = to_darray(markers_, "markers");
                require_shape(x, "markers", {-1, (py::ssize_t)r.M, 3});
                py::ssize_t F = x.shape(0);
                if (F == 0) value_error("markers must hold at least one frame");
                if (threads < 0) value_error("threads must be >= 0");
                const cgp_rig_solve_opts o = solve_opts(smooth, sparsity, max_iterations);
                return solve_sequence_call(r, F, pfn, progress, [&](double *W, cgp_rig_report *reps, cgp_error *e) {
                    return cgp_rig_solve_sequence(r.h.get(), (size_t)F, x.data(), &o, W, reps, threads, e);
                });
            },
            py::arg("markers"), py::arg("smooth") = 0.0, py::arg("sparsity") = 0.0, py::arg("max_iterations") = 0,
            py::arg("threads") = 0, py::arg("progress") = py::none())
        .def(
            "solve_toward",
            [](const InverseRig &r, py::handle markers_, py::handle prior_, double weight, double sparsity,
               int threads, py::object progress) {
                const cgp_progress_fn pfn = PyProgress::fn_of(progress);
                darray x = to_darray(markers_, "markers");
                require_shape(x, "markers", {-1, (py::ssize_t)r.M, 3});
                py::ssize_t F = x.shape(0);
                if (F == 0) value_error("markers must hold at least one frame");
                darray p = to_darray(prior_, "prior");
                require_shape(p, "prior", {F, (py::ssize_t)r.K});
                if (threads < 0) value_error("threads must be >= 0");
                const cgp_rig_solve_opts o = solve_opts(weight, sparsity, 0);
                return solve_sequence_call(r, F, pfn, progress, [&](double *W, cgp_rig_report *reps, cgp_error *e) {
                    return cgp_rig_solve_sequence_toward(r.h.get(), (size_t)F, x.data(), p.data(), &o, W, reps, threads,
                                                         e);
                });
            },
            py::arg("markers"), py::arg("prior"), py::arg("weight"), py::arg("sparsity") = 0.0, py::arg("threads") = 0,
            py::arg("progress") = py::none())
        .def(
            "solve_frame",
            [](InverseRig &r, py::handle markers_, py::object warm_, py::object target_, double smooth,
               double sparsity, int max_iterations) {
                darray x = to_darray(markers_, "markers");
                require_shape(x, "markers", {(py::ssize_t)r.M, 3});
                darray warm, target;
                if (!warm_.is_none()) {
                    warm = to_darray(warm_, "warm");
                    require_shape(warm, "warm", {(py::ssize_t)r.K});
                }
                if (!target_.is_none()) {
                    target = to_darray(target_, "target");
                    require_shape(target, "target", {(py::ssize_t)r.K});
                }
                cgp_rig_solve_opts o = solve_opts(smooth, sparsity, max_iterations);
                py::array_t<double> w((py::ssize_t)r.K);
                cgp_rig_report rep{};
                cgp_error e{};
                // the GIL stays held: it serialises the use of this object's one scratch
                check(cgp_rig_solve_frame(r.h.get(), r.scratch.get(), x.data(), warm_.is_none() ? nullptr : warm.data(),
                                          target_.is_none() ? nullptr : target.data(), &o, w.mutable_data(), &rep, &e),
                      e);
                py::dict d;
                d["residual"] = rep.residual;
                d["iterations"] = rep.iterations;
                d["n_free"] = rep.n_free;
                d["n_lower"] = rep.n_lower;
                d["n_upper"] = rep.n_upper;
                return py::make_tuple(w, d);
            },
            py::arg("markers"), py::arg("warm") = py::none(), py::arg("target") = py::none(), py::arg("smooth") = 0.0,
            py::arg("sparsity") = 0.0, py::arg("max_iterations") = 0);
    // The low-rank weight models' factorisation (cgp_weight_factor): (latent (n, rank), loadings (K, rank),
    // determined (n,) bool).
    m.def(
        "weight_factor",
        [](py::handle w_in_, py::handle w_ed_, py::handle lower_, py::handle upper_, int model, size_t rank) {
            darray w_in = to_darray(w_in_, "weights_in");
            require_shape(w_in, "weights_in", {-1, -1});
            const py::ssize_t n = w_in.shape(0), K = w_in.shape(1);
            darray w_ed = to_darray(w_ed_, "weights_edited");
            require_shape(w_ed, "weights_edited", {n, K});
            darray lo, hi;
            if (!lower_.is_none()) {
                lo = to_darray(lower_, "lower");
                require_shape(lo, "lower", {K});
            }
            if (!upper_.is_none()) {
                hi = to_darray(upper_, "upper");
                require_shape(hi, "upper", {K});
            }
            py::array_t<double> U({n, (py::ssize_t)rank}), A({K, (py::ssize_t)rank});
            py::array_t<bool> det(n);
            std::vector<unsigned char> d8((size_t)n);
            cgp_error e{};
            cgp_status st;
            {
                py::gil_scoped_release nogil;
                st = cgp_weight_factor((size_t)n, (size_t)K, w_in.data(), w_ed.data(), lower_.is_none() ? nullptr : lo.data(),
                                       upper_.is_none() ? nullptr : hi.data(), model, rank, U.mutable_data(),
                                       A.mutable_data(), d8.data(), &e);
            }
            check(st, e);
            for (py::ssize_t i = 0; i < n; ++i) det.mutable_at(i) = d8[(size_t)i] != 0;
            return py::make_tuple(U, A, det);
        },
        py::arg("weights_in"), py::arg("weights_edited"), py::arg("lower"), py::arg("upper"), py::arg("model"),
        py::arg("rank"));
}

}  // namespace cgp_py
