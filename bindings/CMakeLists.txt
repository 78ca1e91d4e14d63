# The pybind11 module cgp._cgp: thin wrappers over the C ABI, one file per concept.
enable_language(CXX)
set(CMAKE_CXX_STANDARD 17)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
find_package(Python 3.9 REQUIRED COMPONENTS Interpreter Development.Module)
find_package(pybind11 CONFIG REQUIRED)

pybind11_add_module(_cgp
  cgp_module.cpp
  bind_gp.cpp
  bind_region_model.cpp
  bind_solver.cpp
  bind_deformer.cpp
  bind_style.cpp
  bind_editor.cpp
  bind_rig.cpp
  bind_face.cpp
)
target_link_libraries(_cgp PRIVATE cgp::cgp)
target_compile_definitions(_cgp PRIVATE CGP_VERSION_INFO="${PROJECT_VERSION}")
install(TARGETS _cgp DESTINATION cgp)
