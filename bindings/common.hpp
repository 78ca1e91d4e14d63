// Shared helpers of the binding files: argument conversion that names the argument, status -> exception.
#pragma once

#include <pybind11/numpy.h>
#include <pybind11/pybind11.h>
#include <pybind11/stl.h>

#include <atomic>
#include <cstdio>
#include <functional>
#include <initializer_list>
#include <memory>
#include <mutex>
#include <optional>
#include <string>
#include <thread>
#include <vector>

#include "cgp/cgp.h"

namespace py = pybind11;

namespace cgp_py {

using darray = py::array_t<double, py::array::c_style | py::array::forcecast>;
using farray = py::array_t<float, py::array::c_style | py::array::forcecast>;
using iarray = py::array_t<int64_t, py::array::c_style | py::array::forcecast>;

// Raises the cgp.errors class for err.status (a ValueError subclass for bad input) with err.msg.
[[noreturn]] void raise_error(const cgp_error &err);

inline void check(cgp_status status, const cgp_error &err) {
    if (status != CGP_OK) raise_error(err);
}

// Converts obj to a C-contiguous float64 array; TypeError naming `name` when it is not numeric.
darray to_darray(const py::handle &obj, const char *name);
farray to_farray(const py::handle &obj, const char *name);
// Converts obj to int64 indices; TypeError when it is not integral (floats are refused, not truncated).
iarray to_iarray(const py::handle &obj, const char *name);

// ValueError naming `name` unless a.ndim() is one of the allowed and each dim matches (-1 = any).
void require_shape(const py::array &a, const char *name, std::initializer_list<py::ssize_t> shape);

// A triangle mesh and its handle vertices as C takes them (cgp_deformer_create, cgp_face_create): vertices (n, 3)
// float64, triangles (m, 3) and handle vertex indices (h,) int64, each converted and checked under its name.
struct mesh_arrays {
    darray vertices;
    iarray faces, handles;
};
mesh_arrays to_mesh_arrays(const py::handle &vertices, const char *vertices_name, const py::handle &faces,
                           const char *faces_name, const py::handle &handles, const char *handles_name);
// The thin-shell options both take, from their shared arguments (the rest at cgp_deformer_opts_default's).
cgp_deformer_opts deformer_opts(double stretch, double bend, int precision);  // bind_deformer.cpp
[[noreturn]] void value_error(const std::string &msg);  // raises cgp.errors.InvalidArgumentError
[[noreturn]] void type_error(const std::string &msg);

// path.c_str() for the C library; ValueError naming `name` when the path holds a NUL byte (C would see it
// cut short there: another file). Call with the GIL held.
inline const char *c_path(const std::string &path, const char *name = "path") {
    if (path.find('\0') != std::string::npos) value_error(std::string(name) + " holds a NUL byte");
    return path.c_str();
}

// Holds a C handle and destroys it with its cgp_*_destroy.
template <class T, void (*Destroy)(T *)> struct handle_deleter {
    void operator()(T *p) const { Destroy(p); }
};
template <class T, void (*Destroy)(T *)> using unique_handle = std::unique_ptr<T, handle_deleter<T, Destroy>>;

// The C handle held by another concept's binding object, for bindings that combine concepts (the style
// file and the editor). TypeError naming `arg` when obj is not of that class; ValueError when it holds none.
// Each is defined next to the wrapper class it reads.
const cgp_gp *gp_handle_of(const py::handle &obj, const char *arg);
const cgp_region_model *region_model_handle_of(const py::handle &obj, const char *arg);
const cgp_constraints *constraints_handle_of(const py::handle &obj, const char *arg);
const cgp_style *style_of(const py::handle &obj);  // bind_style.cpp
const cgp_rig *rig_handle_of(const py::handle &obj, const char *arg);  // bind_rig.cpp
const cgp_face *face_of(const py::handle &obj);  // bind_face.cpp
// The rig solve's per-frame reports as stacked arrays (rig_residual, rig_iterations, ...): bind_rig.cpp.
py::dict rig_reports_dict(const std::vector<cgp_rig_report> &r);

// Solver reports (bind_solver.cpp): the method's name, and per-frame reports as a dict of stacked arrays
// ((F,) per frame, (F, n_constraints) per constraint); at(f) is frame f's report.
const char *solver_method_name(cgp_solver_method m);
py::dict solve_reports_dict(size_t frames, size_t n_constraints,
                            const std::function<const cgp_solve_report &(size_t)> &at);

// One function per concept registers its classes and functions on the module.
void bind_core(py::module_ &m);
void bind_gp(py::module_ &m);
void bind_region_model(py::module_ &m);
void bind_solver(py::module_ &m);
void bind_deformer(py::module_ &m);
void bind_style(py::module_ &m);
void bind_editor(py::module_ &m);
void bind_rig(py::module_ &m);
void bind_face(py::module_ &m);

}  // namespace cgp_py

// The mutex of a C handle whose calls the binding makes with the GIL released (one call at a time on the
// handle). A plain std::mutex deadlocks when the thread holding it locks again, which is what a progress
// callback calling back into the object of the running call does: refuse_reentry (GIL held, before releasing
// it) raises cgp.errors.StateError there instead; other threads wait in handle_lock as on a mutex.
struct handle_mutex {
    std::mutex mu;
    std::atomic<std::thread::id> owner{};  // the thread inside, else id() (only it can see its own id here)
};
inline void refuse_reentry(const handle_mutex &m, const char *what) {
    if (m.owner.load() == std::this_thread::get_id()) {
        cgp_error e{};
        e.status = CGP_ERR_BAD_STATE;
        snprintf(e.msg, sizeof e.msg, "%s: called from inside one of its own running calls (its progress "
                 "callback?); use another %s there", what, what);
        cgp_py::raise_error(e);
    }
}
struct handle_lock {
    handle_mutex &m;
    explicit handle_lock(handle_mutex &m_) : m(m_) {
        m.mu.lock();
        m.owner.store(std::this_thread::get_id());
    }
    ~handle_lock() {
        m.owner.store(std::thread::id());
        m.mu.unlock();
    }
    handle_lock(const handle_lock &) = delete;
    handle_lock &operator=(const handle_lock &) = delete;
};

// A Python progress callable behind a cgp_<handle>_set_progress (or cgp_region_model_opts.progress): called
// with the GIL re-taken; a true return or an exception stops the C call (CGP_ERR_CANCELLED), and the exception
// is re-raised by rethrow() once the call is back (before check(), so the caller sees their own exception).
struct PyProgress {
    py::object fn;
    std::optional<py::error_already_set> raised;
    static int call(void *user, double fraction) {
        auto *p = static_cast<PyProgress *>(user);
        py::gil_scoped_acquire gil;
        try {
            py::object r = p->fn(fraction);
            return !r.is_none() && r.cast<bool>() ? 1 : 0;
        } catch (py::error_already_set &e) {
            p->raised.emplace(std::move(e));
            return 1;
        }
    }
    // The C callback for `progress` (None: no callback); a non-callable is a TypeError naming the argument.
    static cgp_progress_fn fn_of(const py::object &progress) {
        if (progress.is_none()) return nullptr;
        if (!PyCallable_Check(progress.ptr())) throw py::type_error("progress must be callable or None");
        return PyProgress::call;
    }
    void rethrow() {
        if (raised) {
            auto e = std::move(*raised);
            raised.reset();
            throw std::move(e);
        }
    }
};
