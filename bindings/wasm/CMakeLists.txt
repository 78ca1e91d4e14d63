# build-wasm/cgp_runtime.wasm: the engine runtime (cgp::runtime) as a WASI reactor module (no main; the host
# calls _initialize, then the exports below) for bindings/wasm/cgp.mjs. Configure with the wasm32-wasi
# toolchain (cmake/wasm32-wasi.cmake) and -DCGP_RUNTIME_ONLY=ON -DCGP_BUILD_WASM=ON; see `make test-wasm`.
if(NOT CMAKE_SYSTEM_NAME STREQUAL "WASI")
  message(FATAL_ERROR "CGP_BUILD_WASM needs -DCMAKE_TOOLCHAIN_FILE=cmake/wasm32-wasi.cmake")
endif()
if(NOT TARGET cgp_runtime)
  message(FATAL_ERROR "CGP_BUILD_WASM links the engine runtime (target cgp_runtime, -DCGP_RUNTIME_ONLY=ON)")
endif()

add_executable(cgp_runtime_wasm cgp_wasm.c wasi_compat.c)
set_target_properties(cgp_runtime_wasm PROPERTIES OUTPUT_NAME cgp_runtime SUFFIX ".wasm"
                                                  RUNTIME_OUTPUT_DIRECTORY "${PROJECT_BINARY_DIR}")
target_link_libraries(cgp_runtime_wasm PRIVATE cgp_runtime)
target_compile_options(cgp_runtime_wasm PRIVATE -Wall -Wextra $<$<BOOL:${CGP_WERROR}>:-Werror>)

# Exactly what cgp.mjs calls: the linker keeps these and drops everything they do not reach.
set(CGP_WASM_EXPORTS
  malloc free
  cgp_version_string cgp_status_string
  cgp_style_load_memory cgp_style_destroy cgp_style_n_markers cgp_style_fps cgp_style_guard_enabled
  cgp_style_layout_json cgp_style_source_neutral
  cgp_wasm_editor_create cgp_wasm_error_size cgp_wasm_error_msg_offset
  cgp_face_load_memory cgp_face_destroy cgp_face_n_vertices cgp_face_n_markers
  cgp_editor_destroy cgp_editor_n_vertices cgp_editor_edit_frame cgp_editor_edit_sequence
  cgp_wasm_editor_set_progress cgp_wasm_editor_set_rig cgp_wasm_constraint_params cgp_wasm_layout
  cgp_constraints_create cgp_constraints_destroy cgp_constraints_count cgp_constraints_add_keep_speech
  cgp_constraints_add_keep_expression cgp_constraints_add_keep_offset cgp_constraints_add_regions
  cgp_constraints_add_timeline cgp_constraints_add_marker_distance cgp_constraints_add_marker_position
  cgp_constraints_add_marker_trajectory cgp_editor_set_constraints
  cgp_style_gp cgp_gp_d_out cgp_gp_mean_edit cgp_style_region_model cgp_region_model_shape
  cgp_rig_create cgp_rig_destroy cgp_rig_n_shapes cgp_rig_n_markers
  cgp_editor_edit_frame_weights cgp_editor_edit_sequence_weights cgp_editor_set_weight_space
  cgp_editor_set_key_frames cgp_style_n_key_frames cgp_style_key_frames cgp_style_key_markers)
list(TRANSFORM CGP_WASM_EXPORTS PREPEND "-Wl,--export=")
target_link_options(cgp_runtime_wasm PRIVATE -mexec-model=reactor ${CGP_WASM_EXPORTS}
                    -Wl,--gc-sections -Wl,--strip-all -Wl,-z,stack-size=1048576)
