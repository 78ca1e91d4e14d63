# CMake 3.25 has no WASI platform file: this minimal one (found through the toolchain's CMAKE_MODULE_PATH)
# names the wasm32-wasi outputs. Only static libraries and .wasm modules are built for it (`make test-wasm`
# builds the one target cgp_runtime_wasm); shared libraries are left "supported" so that the runtime's shared
# variant (libcgp/CMakeLists.txt) stays a separate, never-built target instead of a second libcgp_runtime.a.
set(CMAKE_EXECUTABLE_SUFFIX ".wasm")
set(CMAKE_STATIC_LIBRARY_PREFIX "lib")
set(CMAKE_STATIC_LIBRARY_SUFFIX ".a")
