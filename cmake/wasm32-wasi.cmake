# Toolchain for the WebAssembly build of the engine runtime: Debian's clang 14 targeting wasm32-wasi, with
# wasi-libc (headers /usr/include/wasm32-wasi, libraries /usr/lib/wasm32-wasi: Debian splits them, so there is
# no single --sysroot), lld-14's wasm-ld and libclang-rt-14-dev-wasm32's builtins. Chosen over Debian's
# emscripten (about 805 MB with its own LLVM): these add a few MB to the clang the project already installs.
#   cmake -S . -B build-wasm -DCMAKE_TOOLCHAIN_FILE=cmake/wasm32-wasi.cmake -DCGP_RUNTIME_ONLY=ON -DCGP_BUILD_WASM=ON
set(CMAKE_SYSTEM_NAME WASI)
list(APPEND CMAKE_MODULE_PATH "${CMAKE_CURRENT_LIST_DIR}") # Platform/WASI.cmake
set(CMAKE_SYSTEM_VERSION 1)
set(CMAKE_SYSTEM_PROCESSOR wasm32)
set(triple wasm32-wasi)

find_program(CGP_WASM_CLANG NAMES clang-14 clang REQUIRED)
set(CMAKE_C_COMPILER "${CGP_WASM_CLANG}")
set(CMAKE_C_COMPILER_TARGET ${triple})
# wasi_compat.h declares the two POSIX calls WASI lacks (mkstemp, fchmod; defined failing in wasi_compat.c).
get_filename_component(CGP_WASI_COMPAT "${CMAKE_CURRENT_LIST_DIR}/../bindings/wasm/wasi_compat.h" ABSOLUTE)
# -msimd128: the portable kernels vectorise (node >= 16 and current browsers run wasm SIMD); -ffp-contract=off:
# no fusing anywhere, as the native builds (ISO C mode) do not fuse either
set(CMAKE_C_FLAGS_INIT "-isystem /usr/include/wasm32-wasi -include ${CGP_WASI_COMPAT} -msimd128 -ffp-contract=off")
set(CMAKE_EXE_LINKER_FLAGS_INIT "-fuse-ld=lld -L/usr/lib/wasm32-wasi")

# Static libraries only; nothing from the host.
set(BUILD_SHARED_LIBS OFF CACHE BOOL "" FORCE)
set(CMAKE_POSITION_INDEPENDENT_CODE OFF CACHE BOOL "" FORCE)
set(CMAKE_TRY_COMPILE_TARGET_TYPE STATIC_LIBRARY)
set(CMAKE_FIND_ROOT_PATH /usr/include/wasm32-wasi /usr/lib/wasm32-wasi)
set(CMAKE_FIND_ROOT_PATH_MODE_PROGRAM NEVER)
set(CMAKE_FIND_ROOT_PATH_MODE_LIBRARY ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_INCLUDE ONLY)
set(CMAKE_FIND_ROOT_PATH_MODE_PACKAGE ONLY)
