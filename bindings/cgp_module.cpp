// cgp._cgp: the pybind11 module. Conventions: check shapes and dtypes here (naming the argument), take
// pointers, release the GIL, call the C ABI, and map a cgp_status to a cgp.errors exception.
#include "common.hpp"

#include <sstream>

namespace cgp_py {

static py::object error_class(cgp_status status) {
    py::module_ errors = py::module_::import("cgp.errors");
    switch (status) {
    case CGP_ERR_INVALID_ARG: return errors.attr("InvalidArgumentError");
    case CGP_ERR_NONFINITE: return errors.attr("NonFiniteError");
    case CGP_ERR_OUT_OF_MEMORY: return errors.attr("OutOfMemoryError");
    case CGP_ERR_NOT_POSDEF: return errors.attr("NotPositiveDefiniteError");
    case CGP_ERR_NO_CONVERGENCE: return errors.attr("ConvergenceError");
    case CGP_ERR_CANCELLED: return errors.attr("CancelledError");
    case CGP_ERR_UNINITIALIZED_OPTS: return errors.attr("InvalidArgumentError");
    case CGP_ERR_BAD_STATE: return errors.attr("StateError");
    case CGP_ERR_IO: return errors.attr("FileError");
    case CGP_ERR_BAD_FORMAT: return errors.attr("FileFormatError");
    case CGP_ERR_UNSUPPORTED_VERSION: return errors.attr("FileVersionError");
    default: return errors.attr("Error");
    }
}

void raise_error(const cgp_error &err) {
    py::object cls = error_class(err.status);
    std::string msg = err.msg[0] ? err.msg : cgp_status_string(err.status);
    PyErr_SetString(cls.ptr(), msg.c_str());
    throw py::error_already_set();
}

// A shape or value the binding refuses is cgp.errors.InvalidArgumentError (a ValueError), the class C's
// CGP_ERR_INVALID_ARG maps to, so Python sees one exception type per fault whichever layer checked it.
void value_error(const std::string &msg) {
    PyErr_SetString(error_class(CGP_ERR_INVALID_ARG).ptr(), msg.c_str());
    throw py::error_already_set();
}
void type_error(const std::string &msg) { throw py::type_error(msg); }

template <class A> static A convert(const py::handle &obj, const char *name, const char *what) {
    if (obj.is_none()) type_error(std::string(name) + " must be " + what + ", not None");
    if (py::isinstance<py::str>(obj) || py::isinstance<py::bytes>(obj))
        type_error(std::string(name) + " must be " + what + ", not a string");
    A a = A::ensure(obj);
    if (!a) {
        PyErr_Clear();
        type_error(std::string(name) + " must be " + what + " (got " +
                   std::string(py::str(py::type::of(obj).attr("__name__"))) + ")");
    }
    return a;
}

darray to_darray(const py::handle &obj, const char *name) {
    if (py::isinstance<py::array>(obj)) {
        auto kind = py::reinterpret_borrow<py::array>(obj).dtype().kind();
        if (kind != 'f' && kind != 'i' && kind != 'u' && kind != 'b')
            type_error(std::string(name) + " must be a numeric array (got dtype kind '" + kind + "')");
    }
    return convert<darray>(obj, name, "a float array");
}

farray to_farray(const py::handle &obj, const char *name) {
    if (py::isinstance<py::array>(obj)) {
        auto kind = py::reinterpret_borrow<py::array>(obj).dtype().kind();
        if (kind != 'f' && kind != 'i' && kind != 'u')
            type_error(std::string(name) + " must be a numeric array (got dtype kind '" + kind + "')");
    }
    return convert<farray>(obj, name, "a float array");
}

iarray to_iarray(const py::handle &obj, const char *name) {
    py::array probe = py::array::ensure(obj);
    if (!probe) {
        PyErr_Clear();
        type_error(std::string(name) + " must be an integer array");
    }
    char kind = probe.dtype().kind();
    if (probe.size() > 0 && kind != 'i' && kind != 'u')
        type_error(std::string(name) + " must hold integers (got dtype kind '" + kind + "')");
    return convert<iarray>(obj, name, "an integer array");
}

void require_shape(const py::array &a, const char *name, std::initializer_list<py::ssize_t> shape) {
    bool ok = a.ndim() == (py::ssize_t)shape.size();
    size_t i = 0;
    for (auto want : shape) {
        if (!ok) break;
        if (want >= 0 && a.shape(i) != want) ok = false;
        ++i;
    }
    if (!ok) {
        std::ostringstream s;
        s << name << " must have shape (";
        i = 0;
        for (auto want : shape) {
            s << (i ? ", " : "");
            if (want >= 0) s << want; else s << "*";
            ++i;
        }
        s << (shape.size() == 1 ? ",)" : ")") << ", got (";
        for (py::ssize_t k = 0; k < a.ndim(); ++k) s << (k ? ", " : "") << a.shape(k);
        s << (a.ndim() == 1 ? ",)" : ")");
        value_error(s.str());
    }
}

mesh_arrays to_mesh_arrays(const py::handle &vertices, const char *vertices_name, const py::handle &faces,
                           const char *faces_name, const py::handle &handles, const char *handles_name) {
    mesh_arrays m{to_darray(vertices, vertices_name), to_iarray(faces, faces_name), to_iarray(handles, handles_name)};
    require_shape(m.vertices, vertices_name, {-1, 3});
    require_shape(m.faces, faces_name, {-1, 3});
    require_shape(m.handles, handles_name, {-1});
    return m;
}

void bind_core(py::module_ &m) {
    m.def("version", &cgp_version, "The C library's version as (major << 16) | (minor << 8) | patch.");
    m.def("version_string", &cgp_version_string, "The C library's version string.");
    m.attr("LABEL_SPEECH") = (int)CGP_LABEL_SPEECH;
    m.attr("LABEL_EXPRESSION") = (int)CGP_LABEL_EXPRESSION;
    m.def("status_string", [](int s) { return std::string(cgp_status_string((cgp_status)s)); },
          py::arg("status"), "The C library's name for a cgp_status code.");
}

}  // namespace cgp_py

PYBIND11_MODULE(_cgp, m) {
    m.doc() = "libcgp C ABI bindings (use the cgp package, not this module directly)";
    m.attr("__version__") = cgp_version_string();
    cgp_py::bind_core(m);
    // @@bindings: one bind_<concept>(m) call per concept, below.
    cgp_py::bind_gp(m);
    cgp_py::bind_region_model(m);
    cgp_py::bind_solver(m);
    cgp_py::bind_deformer(m);
    cgp_py::bind_style(m);
    cgp_py::bind_editor(m);
    cgp_py::bind_rig(m);
    cgp_py::bind_face(m);
}
