// Bindings of the constraint lists and the soft-constrained solver (section `solver` of cgp.h).
#include "common.hpp"

#include <mutex>

#include <cmath>
#include <cstring>
#include <string>
#include <vector>

namespace cgp_py {

namespace {

using constraints_handle = unique_handle<cgp_constraints, cgp_constraints_destroy>;
using solver_handle = unique_handle<cgp_solver, cgp_solver_destroy>;

cgp_solver_method parse_method(const std::string &s) {
    if (s == "lm") return CGP_SOLVER_LM;
    if (s == "slsqp") return CGP_SOLVER_SLSQP;
    if (s == "hard") return CGP_SOLVER_HARD;
    value_error("method must be 'lm', 'slsqp' or 'hard', got '" + s + "'");
}

struct Constraints {
    constraints_handle h;
    Constraints() {
        cgp_constraints *c = nullptr;
        cgp_error err;
        check(cgp_constraints_create(nullptr, &c, &err), err);
        h.reset(c);
    }
};

cgp_constraint_params make_params(double weight, int64_t frame_begin, int64_t frame_end, double tolerance,
                                  double scale) {
    cgp_constraint_params p;
    p = cgp_constraint_params_default();
    p.weight = weight;
    p.frame_begin = frame_begin;
    p.frame_end = frame_end < 0 ? CGP_FRAME_END : frame_end;
    p.tolerance = tolerance;
    p.scale = scale;
    return p;
}

size_t to_index(int64_t v, const char *name) {
    if (v < 0) value_error(std::string(name) + " = " + std::to_string(v) + " is negative");
    return (size_t)v;
}

py::dict report_dict(const cgp_solve_report &r) {
    py::dict d;
    size_t n = (size_t)r.n_constraints;
    d["method"] = solver_method_name(r.method);
    d["iterations"] = r.iterations;
    d["rounds"] = r.rounds;
    d["n_fixed"] = r.n_fixed;
    d["all_met"] = (bool)r.all_met;
    d["blend"] = r.blend;
    d["objective"] = r.objective;
    py::array_t<double> w(n), res(n), tol(n), req(n);
    py::array_t<bool> act(n), ex(n), met(n);
    for (size_t i = 0; i < n; ++i) {
        w.mutable_at(i) = r.weight[i];
        res.mutable_at(i) = r.residual[i];
        req.mutable_at(i) = r.requested[i];
        tol.mutable_at(i) = r.tolerance[i];
        act.mutable_at(i) = r.active[i] != 0;
        ex.mutable_at(i) = r.exact[i] != 0;
        met.mutable_at(i) = r.met[i] != 0;
    }
    d["weight"] = w;
    d["residual"] = res;
    d["requested"] = req;
    d["tolerance"] = tol;
    d["active"] = act;
    d["exact"] = ex;
    d["met"] = met;
    return d;
}

struct Solver {
    solver_handle h;
    size_t d = 0, M = 0, R = 0;
    // solve_sequence sets the handle's progress callback for its call, so sequence calls run one at a time on
    // a solver (each is threaded inside); shared_ptr keeps the struct movable.
    std::shared_ptr<handle_mutex> seq = std::make_shared<handle_mutex>();
};

std::vector<int> to_int_vector(const py::handle &obj, const char *name, size_t n) {
    iarray a = to_iarray(obj, name);
    require_shape(a, name, {(py::ssize_t)n});
    std::vector<int> v(n);
    for (size_t i = 0; i < n; ++i) {
        int64_t x = a.at(i);
        if (x < INT32_MIN || x > INT32_MAX) value_error(std::string(name) + " holds a value out of the int range");
        v[i] = (int)x;
    }
    return v;
}

}  // namespace

const cgp_constraints *constraints_handle_of(const py::handle &obj, const char *arg) {
    if (!py::isinstance<Constraints>(obj))
        type_error(std::string(arg) + " must be a cgp._cgp.Constraints, got " +
                   std::string(py::str(py::type::of(obj).attr("__name__"))));
    const cgp_constraints *c = obj.cast<const Constraints &>().h.get();
    if (c == nullptr) value_error(std::string(arg) + " holds no constraint list");
    return c;
}

const char *solver_method_name(cgp_solver_method m) {
    switch (m) {
    case CGP_SOLVER_LM: return "lm";
    case CGP_SOLVER_SLSQP: return "slsqp";
    case CGP_SOLVER_HARD: return "hard";
    case CGP_SOLVER_CLOSED_FORM: return "closed_form";
    case CGP_SOLVER_NONE: return "none";
    }
    return "?";
}

py::dict solve_reports_dict(size_t frames, size_t n_constraints,
                            const std::function<const cgp_solve_report &(size_t)> &at) {
    py::ssize_t F = (py::ssize_t)frames, n = (py::ssize_t)n_constraints;
    py::array_t<double> w({F, n}), res({F, n}), tol({F, n}), req({F, n});
    py::array_t<bool> act({F, n}), ex({F, n}), met({F, n});
    py::array_t<int64_t> iters(F), rounds(F), nfixed(F);
    py::array_t<double> blend(F), obj(F);
    py::array_t<bool> all_met(F);
    py::list methods;
    for (py::ssize_t f = 0; f < F; ++f) {
        const cgp_solve_report &r = at((size_t)f);
        for (py::ssize_t i = 0; i < n; ++i) {
            w.mutable_at(f, i) = r.weight[i];
            res.mutable_at(f, i) = r.residual[i];
            req.mutable_at(f, i) = r.requested[i];
            tol.mutable_at(f, i) = r.tolerance[i];
            act.mutable_at(f, i) = r.active[i] != 0;
            ex.mutable_at(f, i) = r.exact[i] != 0;
            met.mutable_at(f, i) = r.met[i] != 0;
        }
        iters.mutable_at(f) = r.iterations;
        rounds.mutable_at(f) = r.rounds;
        nfixed.mutable_at(f) = r.n_fixed;
        blend.mutable_at(f) = r.blend;
        obj.mutable_at(f) = r.objective;
        all_met.mutable_at(f) = r.all_met != 0;
        methods.append(solver_method_name(r.method));
    }
    py::dict d;
    d["method"] = methods;
    d["iterations"] = iters;
    d["rounds"] = rounds;
    d["n_fixed"] = nfixed;
    d["all_met"] = all_met;
    d["blend"] = blend;
    d["objective"] = obj;
    d["weight"] = w;
    d["residual"] = res;
    d["requested"] = req;
    d["tolerance"] = tol;
    d["active"] = act;
    d["exact"] = ex;
    d["met"] = met;
    return d;
}

void bind_solver(py::module_ &m) {
    py::class_<Constraints>(m, "Constraints", "A C constraint list (cgp_constraints); see cgp.constraints.")
        .def(py::init<>())
        .def("__len__", [](const Constraints &c) { return cgp_constraints_count(c.h.get()); })
        .def("add_keep",
             [](Constraints &c, const std::string &kind, const py::object &offset_, double weight, int64_t fb,
                int64_t fe, double tol, double scale) {
                 cgp_constraint_kind k;
                 if (kind == "speech") k = CGP_CONSTRAINT_KEEP_SPEECH;
                 else if (kind == "expression") k = CGP_CONSTRAINT_KEEP_EXPRESSION;
                 else value_error("kind must be 'speech' or 'expression', got '" + kind + "'");
                 cgp_constraint_params p = make_params(weight, fb, fe, tol, scale);
                 cgp_error err;
                 if (offset_.is_none()) { /* Eq. 5 as written */
                     check(k == CGP_CONSTRAINT_KEEP_SPEECH ? cgp_constraints_add_keep_speech(c.h.get(), &p, &err)
                                                           : cgp_constraints_add_keep_expression(c.h.get(), &p, &err),
                           err);
                     return;
                 }
                 darray off = to_darray(offset_, "offset");
                 require_shape(off, "offset", {-1});
                 check(cgp_constraints_add_keep_offset(c.h.get(), k, off.data(), (size_t)off.shape(0), &p, &err),
                       err);
             },
             py::arg("kind"), py::arg("offset") = py::none(), py::arg("weight") = 1.0, py::arg("frame_begin") = 0,
             py::arg("frame_end") = -1, py::arg("tolerance") = 0.0, py::arg("scale") = 0.0)
        .def("add_regions",
             [](Constraints &c, py::object allowed, double weight, int64_t fb, int64_t fe, double tol, double scale) {
                 iarray a = to_iarray(allowed, "allowed");
                 require_shape(a, "allowed", {-1});
                 std::vector<int> mask((size_t)a.shape(0));
                 for (size_t i = 0; i < mask.size(); ++i) mask[i] = a.at(i) != 0;
                 cgp_constraint_params p = make_params(weight, fb, fe, tol, scale);
                 cgp_error err;
                 check(cgp_constraints_add_regions(c.h.get(), mask.data(), mask.size(), &p, &err), err);
             },
             py::arg("allowed"), py::arg("weight") = 1.0, py::arg("frame_begin") = 0, py::arg("frame_end") = -1,
             py::arg("tolerance") = 0.0, py::arg("scale") = 0.0)
        .def("add_timeline",
             [](Constraints &c, int64_t start, int64_t end, int64_t ease) {
                 cgp_error err;
                 check(cgp_constraints_add_timeline(c.h.get(), start, end, ease, &err), err);
             },
             py::arg("start"), py::arg("end"), py::arg("ease") = 0)
        .def("add_marker_distance",
             [](Constraints &c, int64_t a, int64_t b, double value, bool relative, double weight, int64_t fb,
                int64_t fe, double tol, double scale) {
                 cgp_constraint_params p = make_params(weight, fb, fe, tol, scale);
                 cgp_error err;
                 check(cgp_constraints_add_marker_distance(c.h.get(), to_index(a, "a"), to_index(b, "b"), value,
                                                           relative ? CGP_DISTANCE_RELATIVE : CGP_DISTANCE_ABSOLUTE,
                                                           &p, &err),
                       err);
             },
             py::arg("a"), py::arg("b"), py::arg("value"), py::arg("relative") = false, py::arg("weight") = 1.0,
             py::arg("frame_begin") = 0, py::arg("frame_end") = -1, py::arg("tolerance") = 0.0,
             py::arg("scale") = 0.0)
        .def("add_marker_position",
             [](Constraints &c, int64_t marker, py::object target, double weight, int64_t fb, int64_t fe, double tol,
                double scale) {
                 darray t = to_darray(target, "target");
                 require_shape(t, "target", {3});
                 cgp_constraint_params p = make_params(weight, fb, fe, tol, scale);
                 cgp_error err;
                 check(cgp_constraints_add_marker_position(c.h.get(), to_index(marker, "marker"), t.data(), &p, &err),
                       err);
             },
             py::arg("marker"), py::arg("target"), py::arg("weight") = 1.0, py::arg("frame_begin") = 0,
             py::arg("frame_end") = -1, py::arg("tolerance") = 0.0, py::arg("scale") = 0.0)
        .def("add_marker_trajectory",
             [](Constraints &c, int64_t marker, int64_t start, py::object targets, double weight, double tol,
                double scale) {
                 darray t = to_darray(targets, "targets");
                 require_shape(t, "targets", {-1, 3});
                 cgp_constraint_params p = make_params(weight, 0, -1, tol, scale);
                 cgp_error err;
                 check(cgp_constraints_add_marker_trajectory(c.h.get(), to_index(marker, "marker"), start,
                                                             (size_t)t.shape(0), t.data(), &p, &err),
                       err);
             },
             py::arg("marker"), py::arg("start"), py::arg("targets"), py::arg("weight") = 1.0,
             py::arg("tolerance") = 0.0, py::arg("scale") = 0.0);

    py::class_<Solver>(m, "Solver", "The C per-frame solver (cgp_solver) on plain arrays; see cgp.solver.")
        .def(py::init([](py::object offset, py::object J, py::object labels, py::object fregions,
                         py::object mregions, int64_t n_regions, const std::string &method, double penalty,
                         double weight_cap, int max_rounds, int max_iterations, double length_scale,
                         double marker_tolerance,
                         double relative_tolerance, double feature_tolerance, double requested_share,
                         int exact_fixing,
                         bool closed_form_linear, bool precondition) {
                 darray Ja = to_darray(J, "J");
                 require_shape(Ja, "J", {-1, -1});
                 size_t rows = (size_t)Ja.shape(0), d = (size_t)Ja.shape(1);
                 if (rows % 3 != 0) value_error("J must have 3 * n_markers rows, got " + std::to_string(rows));
                 size_t M = rows / 3;
                 darray off = to_darray(offset, "offset");
                 require_shape(off, "offset", {(py::ssize_t)rows});
                 std::vector<int> lab = to_int_vector(labels, "labels", d);
                 std::vector<int> fr = to_int_vector(fregions, "feature_regions", d);
                 std::vector<int> mr = to_int_vector(mregions, "marker_regions", M);
                 if (n_regions <= 0) value_error("n_regions must be > 0");
                 cgp_solver_opts o;
                 o = cgp_solver_opts_default();
                 o.method = parse_method(method);
                 o.penalty = penalty;
                 o.weight_cap = weight_cap;
                 o.max_rounds = max_rounds;
                 o.max_iterations = max_iterations;
                 o.length_scale = length_scale;
                 o.marker_tolerance = marker_tolerance;
                 o.relative_tolerance = relative_tolerance;
                 o.feature_tolerance = feature_tolerance;
                 o.requested_share = requested_share;
                 o.exact_fixing = exact_fixing;
                 o.closed_form_linear = closed_form_linear;
                 o.precondition = precondition;
                 cgp_solver *s = nullptr;
                 cgp_error err;
                 check(cgp_solver_create(d, M, off.data(), Ja.data(), lab.data(), fr.data(), mr.data(),
                                         (size_t)n_regions, &o, &s, &err),
                       err);
                 auto out = std::make_unique<Solver>();
                 out->h.reset(s);
                 out->d = d;
                 out->M = M;
                 out->R = (size_t)n_regions;
                 return out;
             }),
             py::arg("offset"), py::arg("J"), py::arg("labels"), py::arg("feature_regions"),
             py::arg("marker_regions"), py::arg("n_regions"), py::arg("method") = "lm", py::arg("penalty") = 50.0,
             py::arg("weight_cap") = 1e6, py::arg("max_rounds") = 8, py::arg("max_iterations") = 200,
             py::arg("length_scale") = 0.0,
             py::arg("marker_tolerance") = cgp_solver_opts_default().marker_tolerance,
             py::arg("relative_tolerance") = cgp_solver_opts_default().relative_tolerance,
             py::arg("feature_tolerance") = cgp_solver_opts_default().feature_tolerance,
             py::arg("requested_share") = cgp_solver_opts_default().requested_share, py::arg("exact_fixing") = 1,
             py::arg("closed_form_linear") = true, py::arg("precondition") = true)
        .def_property_readonly("n_features", [](const Solver &s) { return s.d; })
        .def_property_readonly("n_markers", [](const Solver &s) { return s.M; })
        .def("solve",
             [](const Solver &s, const Constraints &c, int64_t frame, py::object U, double V, py::object x) {
                 darray Ua = to_darray(U, "U"), xa = to_darray(x, "x");
                 require_shape(Ua, "U", {(py::ssize_t)s.d});
                 require_shape(xa, "x", {(py::ssize_t)s.d});
                 py::array_t<double> y((py::ssize_t)s.d);
                 cgp_solve_report rep;
                 cgp_error err;
                 cgp_status st;
                 {
                     py::gil_scoped_release release;
                     st = cgp_solver_solve(s.h.get(), c.h.get(), frame, Ua.data(), V, xa.data(), y.mutable_data(),
                                           &rep, &err);
                 }
                 check(st, err);
                 return py::make_tuple(y, report_dict(rep));
             },
             py::arg("constraints"), py::arg("frame"), py::arg("U"), py::arg("V"), py::arg("x"))
        .def("solve_sequence",
             [](const Solver &s, const Constraints &c, py::object U, py::object V, py::object X, int threads,
                py::object progress) {
                 const cgp_progress_fn pfn = PyProgress::fn_of(progress);
                 PyProgress pp{progress, std::nullopt};
                 darray Ua = to_darray(U, "U"), Xa = to_darray(X, "X"), Va = to_darray(V, "V");
                 require_shape(Xa, "X", {-1, (py::ssize_t)s.d});
                 py::ssize_t F = Xa.shape(0);
                 require_shape(Ua, "U", {F, (py::ssize_t)s.d});
                 require_shape(Va, "V", {F});
                 py::array_t<double> Y({F, (py::ssize_t)s.d});
                 std::vector<cgp_solve_report> reps((size_t)F);
                 cgp_error err;
                 cgp_status st;
                 refuse_reentry(*s.seq, "Solver");
                 {
                     py::gil_scoped_release release;
                     handle_lock lock(*s.seq);
                     cgp_solver_set_progress(s.h.get(), pfn, &pp, nullptr);
                     st = cgp_solver_solve_sequence(s.h.get(), c.h.get(), (size_t)F, Ua.data(), Va.data(), Xa.data(),
                                                    Y.mutable_data(), reps.data(), threads, &err);
                     cgp_solver_set_progress(s.h.get(), nullptr, nullptr, nullptr);
                 }
                 pp.rethrow();
                 check(st, err);
                 size_t n = cgp_constraints_count(c.h.get());
                 py::dict d = solve_reports_dict((size_t)F, n, [&](size_t f) -> const cgp_solve_report & {
                     return reps[f];
                 });
                 return py::make_tuple(Y, d);
             },
             py::arg("constraints"), py::arg("U"), py::arg("V"), py::arg("X"), py::arg("threads") = 0,
             py::arg("progress") = py::none())
        .def("objective",
             [](const Solver &s, const Constraints &c, int64_t frame, py::object U, double V, py::object x,
                py::object weights, py::object y) {
                 darray Ua = to_darray(U, "U"), xa = to_darray(x, "x"), ya = to_darray(y, "y");
                 require_shape(Ua, "U", {(py::ssize_t)s.d});
                 require_shape(xa, "x", {(py::ssize_t)s.d});
                 require_shape(ya, "y", {(py::ssize_t)s.d});
                 darray wa;
                 const double *wp = nullptr;
                 if (!weights.is_none()) {
                     wa = to_darray(weights, "weights");
                     require_shape(wa, "weights", {(py::ssize_t)cgp_constraints_count(c.h.get())});
                     wp = wa.data();
                 }
                 py::array_t<double> g((py::ssize_t)s.d);
                 double val = 0;
                 cgp_error err;
                 cgp_status st;
                 {
                     py::gil_scoped_release release;
                     st = cgp_solver_objective(s.h.get(), c.h.get(), frame, Ua.data(), V, xa.data(), wp, ya.data(),
                                               &val, g.mutable_data(), &err);
                 }
                 check(st, err);
                 return py::make_tuple(val, g);
             },
             py::arg("constraints"), py::arg("frame"), py::arg("U"), py::arg("V"), py::arg("x"), py::arg("weights"),
             py::arg("y"));

    m.def("solver_eq7_weight",
          [](double P, double q, double cap) {
              double w = 0;
              cgp_error err;
              check(cgp_solver_eq7_weight(P, q, cap, &w, &err), err);
              return w;
          },
          py::arg("P"), py::arg("normalized_residual_sq"), py::arg("cap"),
          "Eq. 7 with the clamp: P / (1 - min(q, 1 - 1/cap)).");
}

}  // namespace cgp_py
