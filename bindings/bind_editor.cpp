// cgp._cgp.Editor: thin wrapper over the editor section of cgp.h (the Pythonic class is cgp.Editor).
#include <optional>
#include "common.hpp"

#include <cstring>
#include <string>
#include <vector>

namespace cgp_py {

namespace {

using editor_handle = unique_handle<cgp_editor, cgp_editor_destroy>;

struct Editor {
    editor_handle h;
    py::object style;       // keeps the cgp._cgp.Style alive (the editor borrows it)
    py::object constraints; // keeps the constraint list alive (the editor borrows it)
    py::object rig;         // keeps the cgp._cgp.InverseRig alive (the editor borrows it)
    py::object face;        // keeps the cgp._cgp.Face alive (the editor shares its basis)
    iarray key_frames;      // the key frames' arrays (the editor borrows them)
    darray key_markers;
    size_t M = 0, n = 0, nc = 0, K = 0;
    bool f32 = false;
};

// Per-frame reports: the solver's stacked arrays (as cgp._cgp.Solver.solve_sequence returns them) plus the
// editor's confidence, guard factor and GP variance per frame.
py::dict reports_dict(const std::vector<cgp_editor_report> &r, size_t nc) {
    py::dict d = solve_reports_dict(r.size(), nc, [&](size_t f) -> const cgp_solve_report & { return r[f].solve; });
    py::ssize_t F = (py::ssize_t)r.size();
    py::array_t<double> conf(F), gf(F), var(F), nov(F);
    for (py::ssize_t f = 0; f < F; ++f) {
        conf.mutable_at(f) = r[(size_t)f].confidence;
        gf.mutable_at(f) = r[(size_t)f].guard_factor;
        var.mutable_at(f) = r[(size_t)f].variance;
        nov.mutable_at(f) = r[(size_t)f].novelty;
    }
    d["confidence"] = conf;
    d["guard_factor"] = gf;
    d["variance"] = var;
    d["novelty"] = nov;
    return d;
}

}  // namespace

namespace {

// The vertices output of a sequence call: F x n x 3 in the editor's vertex type; *data receives its buffer.
py::object sequence_vertices(const Editor &ed, py::ssize_t F, void **data) {
    if (ed.f32) {
        py::array_t<float> v({F, (py::ssize_t)ed.n, (py::ssize_t)3});
        *data = v.mutable_data();
        return std::move(v);
    }
    py::array_t<double> v({F, (py::ssize_t)ed.n, (py::ssize_t)3});
    *data = v.mutable_data();
    return std::move(v);
}

}  // namespace

void bind_editor(py::module_ &m) {
    py::class_<Editor>(m, "Editor", "cgp_editor handle (use cgp.Editor)")
        .def(py::init([](py::object style, py::object V_, py::object F_, py::object mv_, py::object tn_, int guard,
                         double stretch, double bend, int precision, bool f32, int threads, const std::string &method,
                         py::object face_) {
                 const cgp_style *s = style_of(style);
                 cgp_editor_opts o = cgp_editor_opts_default();
                 o.use_guard = guard;
                 o.stretch = stretch;
                 o.bend = bend;
                 o.deformer_precision = precision;
                 o.vertex_type = f32 ? CGP_VERTEX_F32 : CGP_VERTEX_F64;
                 o.threads = threads;
                 if (method == "lm") o.solver.method = CGP_SOLVER_LM;
                 else if (method == "slsqp") o.solver.method = CGP_SOLVER_SLSQP;
                 else if (method == "hard") o.solver.method = CGP_SOLVER_HARD;
                 else value_error("method must be 'lm', 'slsqp' or 'hard', got '" + method + "'");
                 size_t M = cgp_style_n_markers(s);
                 darray V, tn;
                 iarray F, mv;
                 bool mesh = !V_.is_none();
                 if (mesh != !F_.is_none() || mesh != !mv_.is_none())
                     value_error("V, faces and marker_vertices must be given together (or none of them)");
                 const cgp_face *fc = face_.is_none() ? nullptr : face_of(face_);
                 if (fc && mesh) value_error("give either a rest mesh or a face, not both");
                 if (mesh) {
                     V = to_darray(V_, "V");
                     require_shape(V, "V", {-1, 3});
                     F = to_iarray(F_, "faces");
                     require_shape(F, "faces", {-1, 3});
                     mv = to_iarray(mv_, "marker_vertices");
                     require_shape(mv, "marker_vertices", {(py::ssize_t)M});
                 }
                 if (!tn_.is_none()) {
                     tn = to_darray(tn_, "target_neutral");
                     require_shape(tn, "target_neutral", {(py::ssize_t)M, 3});
                 }
                 cgp_editor *out = nullptr;
                 cgp_error e{};
                 cgp_status st;
                 {
                     py::gil_scoped_release nogil;
                     if (fc)
                         st = cgp_editor_create_face(s, fc, tn_.is_none() ? nullptr : tn.data(), &o, &out, &e);
                     else
                         st = cgp_editor_create(s, mesh ? (size_t)V.shape(0) : 0, mesh ? V.data() : nullptr,
                                                mesh ? (size_t)F.shape(0) : 0, mesh ? F.data() : nullptr,
                                                mesh ? mv.data() : nullptr, tn_.is_none() ? nullptr : tn.data(), &o,
                                                &out, &e);
                 }
                 check(st, e);
                 auto *ed = new Editor();
                 ed->h.reset(out);
                 ed->style = style;
                 ed->face = face_;
                 ed->M = M;
                 ed->n = cgp_editor_n_vertices(out);
                 ed->f32 = f32;
                 return ed;
             }),
             py::arg("style"), py::arg("V") = py::none(), py::arg("faces") = py::none(),
             py::arg("marker_vertices") = py::none(), py::arg("target_neutral") = py::none(), py::arg("guard") = -1,
             py::arg("stretch") = 1.0, py::arg("bend") = 1.0, py::arg("precision") = 0, py::arg("float32") = false,
             py::arg("threads") = 0, py::arg("method") = "lm", py::arg("face") = py::none())
        .def(
            "set_constraints",
            [](Editor &ed, py::object clist) {
                const cgp_constraints *c = clist.is_none() ? nullptr : constraints_handle_of(clist, "constraints");
                cgp_error e{};
                check(cgp_editor_set_constraints(ed.h.get(), c, &e), e);
                ed.constraints = clist;
                ed.nc = cgp_constraints_count(c);
            },
            py::arg("constraints"))
        .def(
            "set_key_frames",
            [](Editor &ed, py::object frames_obj, py::object markers_obj) {
                // frames None: no key frames; else (K,) strictly increasing with key_markers (K, M, 3)
                cgp_error e{};
                if (frames_obj.is_none()) {
                    check(cgp_editor_set_key_frames(ed.h.get(), 0, nullptr, nullptr, &e), e);
                    ed.key_frames = iarray();
                    ed.key_markers = darray();
                    return;
                }
                iarray f = to_iarray(frames_obj, "frames");
                darray k = to_darray(markers_obj, "key_markers");
                require_shape(f, "frames", {-1});
                require_shape(k, "key_markers", {f.shape(0), (py::ssize_t)ed.M, 3});
                check(cgp_editor_set_key_frames(ed.h.get(), (size_t)f.shape(0), f.data(), k.data(), &e), e);
                ed.key_frames = f;
                ed.key_markers = k;
            },
            py::arg("frames"), py::arg("key_markers") = py::none())
        .def(
            "set_rig",
            [](Editor &ed, py::object rig, double sparsity, double smooth) {
                const cgp_rig *r = rig.is_none() ? nullptr : rig_handle_of(rig, "rig");
                cgp_rig_solve_opts o = cgp_rig_solve_opts_default();
                o.sparsity = sparsity;
                o.smooth = smooth;
                cgp_error e{};
                check(cgp_editor_set_rig(ed.h.get(), r, &o, &e), e);
                ed.rig = rig;
                ed.K = r ? cgp_rig_n_shapes(r) : 0;
            },
            py::arg("rig"), py::arg("sparsity") = 0.0, py::arg("smooth") = 0.0)
        .def(
            "set_weight_space",
            [](Editor &ed, int space) {
                cgp_error e{};
                check(cgp_editor_set_weight_space(ed.h.get(), space, &e), e);
            },
            py::arg("space"))
        .def_property_readonly("weight_space", [](const Editor &ed) { return cgp_editor_weight_space(ed.h.get()); })
        .def(
            "edit_frame_weights",
            [](Editor &ed, int64_t frame, py::handle weights_obj, py::object prev_obj) {
                if (ed.K == 0) value_error("the editor has no rig: call set_rig first");
                darray W = to_darray(weights_obj, "weights");
                require_shape(W, "weights", {(py::ssize_t)ed.K});
                darray P;
                if (!prev_obj.is_none()) {
                    P = to_darray(prev_obj, "prev");
                    require_shape(P, "prev", {(py::ssize_t)ed.K});
                }
                py::array_t<double> Wout((py::ssize_t)ed.K), out({(py::ssize_t)ed.M, (py::ssize_t)3});
                double conf = 0;
                cgp_rig_report rr{};
                cgp_error e{};
                // the GIL stays held: it serialises the use of the editor's first workspace (as edit_frame)
                check(cgp_editor_edit_frame_weights_from(ed.h.get(), frame, W.data(),
                                                         prev_obj.is_none() ? nullptr : P.data(), Wout.mutable_data(),
                                                         out.mutable_data(), nullptr, &conf, nullptr, &rr, &e),
                      e);
                py::dict d;
                d["rig_residual"] = rr.residual;
                d["rig_iterations"] = rr.iterations;
                return py::make_tuple(Wout, out, conf, d);
            },
            py::arg("frame"), py::arg("weights"), py::arg("prev") = py::none())
        .def(
            "edit_sequence_weights",
            [](Editor &ed, py::handle weights_obj, int64_t first_frame, bool mesh, int threads, py::object progress) {
                if (ed.K == 0) value_error("the editor has no rig: call set_rig first");
                if (!progress.is_none() && !PyCallable_Check(progress.ptr())) type_error("progress must be callable or None");
                darray W = to_darray(weights_obj, "weights");
                require_shape(W, "weights", {-1, (py::ssize_t)ed.K});
                py::ssize_t F = W.shape(0);
                if (F == 0) value_error("weights must hold at least one frame");
                if (mesh && ed.n == 0) value_error("mesh=True needs an editor made with a rest mesh");
                if (first_frame < 0) value_error("first_frame must be >= 0");
                py::array_t<double> Wout({F, (py::ssize_t)ed.K}), out({F, (py::ssize_t)ed.M, (py::ssize_t)3}), conf(F);
                void *vp = nullptr;
                py::object verts = mesh ? sequence_vertices(ed, F, &vp) : py::none();
                std::vector<cgp_editor_report> reps((size_t)F);
                std::vector<cgp_rig_report> rreps((size_t)F);
                double *wp = Wout.mutable_data(), *op = out.mutable_data(), *cp = conf.mutable_data();
                cgp_error e{};
                cgp_status st;
                PyProgress pp{progress, std::nullopt};
                if (!progress.is_none()) check(cgp_editor_set_progress(ed.h.get(), PyProgress::call, &pp, &e), e);
                {
                    py::gil_scoped_release nogil;
                    st = cgp_editor_edit_sequence_weights(ed.h.get(), first_frame, (size_t)F, W.data(), wp, op, vp, cp,
                                                          reps.data(), rreps.data(), threads, &e);
                }
                cgp_editor_set_progress(ed.h.get(), nullptr, nullptr, nullptr);
                if (pp.raised) throw std::move(*pp.raised);
                check(st, e);
                py::dict d = reports_dict(reps, ed.nc);
                for (auto item : rig_reports_dict(rreps)) d[item.first] = item.second;
                return py::make_tuple(Wout, out, verts, conf, d);
            },
            py::arg("weights"), py::arg("first_frame") = 0, py::arg("mesh") = false, py::arg("threads") = 0,
            py::arg("progress") = py::none())
        .def_property_readonly("n_markers", [](const Editor &ed) { return ed.M; })
        .def_property_readonly("n_vertices", [](const Editor &ed) { return ed.n; })
        .def_property_readonly("guard", [](const Editor &ed) { return cgp_editor_guard_in_use(ed.h.get()) != 0; })
        .def_property_readonly("retarget",
                               [](const Editor &ed) {
                                   py::array_t<double> R({3, 3}), k((py::ssize_t)ed.M);
                                   double s = 0;
                                   cgp_error e{};
                                   check(cgp_editor_retarget(ed.h.get(), R.mutable_data(), &s, k.mutable_data(), &e), e);
                                   return py::make_tuple(R, s, k);
                               })
        .def(
            "edit_sequence",
            [](Editor &ed, py::handle markers_obj, int64_t first_frame, bool mesh, int threads, py::object progress) {
                darray x = to_darray(markers_obj, "markers");
                if (!progress.is_none() && !PyCallable_Check(progress.ptr())) type_error("progress must be callable or None");
                require_shape(x, "markers", {-1, (py::ssize_t)ed.M, 3});
                py::ssize_t F = x.shape(0);
                if (F == 0) value_error("markers must hold at least one frame");
                if (mesh && ed.n == 0) value_error("mesh=True needs an editor made with a rest mesh");
                if (first_frame < 0) value_error("first_frame must be >= 0");
                py::array_t<double> out({F, (py::ssize_t)ed.M, (py::ssize_t)3});
                py::array_t<double> conf(F);
                void *vp = nullptr;
                py::object verts = mesh ? sequence_vertices(ed, F, &vp) : py::none();
                std::vector<cgp_editor_report> reps((size_t)F);
                double *op = out.mutable_data(), *cp = conf.mutable_data();
                cgp_error e{};
                cgp_status st;
                PyProgress pp{progress, std::nullopt};
                if (!progress.is_none()) check(cgp_editor_set_progress(ed.h.get(), PyProgress::call, &pp, &e), e);
                {
                    py::gil_scoped_release nogil;
                    st = cgp_editor_edit_sequence(ed.h.get(), first_frame, (size_t)F, x.data(), op, vp, cp,
                                                  reps.data(), threads, &e);
                }
                cgp_editor_set_progress(ed.h.get(), nullptr, nullptr, nullptr);
                if (pp.raised) throw std::move(*pp.raised);
                check(st, e);
                return py::make_tuple(out, verts, conf, reports_dict(reps, ed.nc));
            },
            py::arg("markers"), py::arg("first_frame") = 0, py::arg("mesh") = false, py::arg("threads") = 0,
            py::arg("progress") = py::none())
        .def(
            "edit_frame",
            [](Editor &ed, int64_t frame, py::handle markers_obj, bool mesh) {
                darray x = to_darray(markers_obj, "markers");
                require_shape(x, "markers", {(py::ssize_t)ed.M, 3});
                if (mesh && ed.n == 0) value_error("mesh=True needs an editor made with a rest mesh");
                py::array_t<double> out({(py::ssize_t)ed.M, (py::ssize_t)3});
                py::object verts = py::none();
                void *vp = nullptr;
                if (mesh) {
                    if (ed.f32) {
                        py::array_t<float> v({(py::ssize_t)ed.n, (py::ssize_t)3});
                        vp = v.mutable_data();
                        verts = v;
                    } else {
                        py::array_t<double> v({(py::ssize_t)ed.n, (py::ssize_t)3});
                        vp = v.mutable_data();
                        verts = v;
                    }
                }
                double conf = 0;
                double *op = out.mutable_data();
                cgp_error e{};
                cgp_status st;
                {
                    py::gil_scoped_release nogil;
                    st = cgp_editor_edit_frame(ed.h.get(), frame, x.data(), op, vp, &conf, nullptr, &e);
                }
                check(st, e);
                return py::make_tuple(out, verts, conf);
            },
            py::arg("frame"), py::arg("markers"), py::arg("mesh") = false);

    m.def(
        "similarity_fit",
        [](py::handle src_, py::handle dst_) {
            darray src = to_darray(src_, "source");
            darray dst = to_darray(dst_, "target");
            require_shape(src, "source", {-1, 3});
            require_shape(dst, "target", {src.shape(0), 3});
            py::array_t<double> R({3, 3}), t(3);
            double s = 0;
            cgp_error e{};
            check(cgp_similarity_fit((size_t)src.shape(0), src.data(), dst.data(), R.mutable_data(), &s,
                                     t.mutable_data(), &e),
                  e);
            return py::make_tuple(R, s, t);
        },
        py::arg("source"), py::arg("target"), "Umeyama similarity (R, s, t) minimising |s R source + t - target|^2.");
    m.def(
        "check_edits",
        [](py::handle face_, py::handle frames_, py::handle edited_) {
            darray face = to_darray(face_, "face");
            iarray frames = to_iarray(frames_, "frames");
            darray edited = to_darray(edited_, "edited");
            require_shape(face, "face", {-1, 3});
            require_shape(frames, "frames", {-1});
            require_shape(edited, "edited", {frames.shape(0), face.shape(0), 3});
            cgp_error e{};
            check(cgp_check_edits((size_t)face.shape(0), face.data(), (size_t)frames.shape(0), frames.data(),
                                  edited.data(), &e),
                  e);
        },
        py::arg("face"), py::arg("frames"), py::arg("edited"),
        "cgp_check_edits: InvalidArgumentError naming the frame and marker when an edited marker (K, M, 3) lies "
        "more than 100 face sizes from the face (M, 3).");
    m.def(
        "rigid_fit",
        [](py::handle src_, py::handle dst_) {
            darray src = to_darray(src_, "source");
            darray dst = to_darray(dst_, "target");
            require_shape(src, "source", {-1, 3});
            require_shape(dst, "target", {src.shape(0), 3});
            py::array_t<double> R({3, 3}), t(3);
            cgp_error e{};
            check(cgp_rigid_fit((size_t)src.shape(0), src.data(), dst.data(), R.mutable_data(), t.mutable_data(), &e),
                  e);
            return py::make_tuple(R, t);
        },
        py::arg("source"), py::arg("target"), "Kabsch rigid fit (R, t) minimising |R source + t - target|^2.");
}

}  // namespace cgp_py
