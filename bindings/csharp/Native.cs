// libcgp for C# (Unity and other .NET engines): the P/Invoke declarations of the C ABI (cgp.h) and the
// structs it passes by value. Everything here is internal; the public API is Style, Editor and CgpException.
// The struct layouts mirror cgp.h field for field (sequential, natural alignment); tests/csharp checks their
// sizes and offsets against the C compiler's (abi_probe.c), so a change of cgp.h cannot go unnoticed.
using System;
using System.Runtime.InteropServices;

namespace Cgp
{
    internal static class Native
    {
        // The engine runtime (libcgp_runtime: C11 + libm, cgp_runtime.h) implements everything called here.
        // Mono and Unity resolve "cgp_runtime" to libcgp_runtime.so / libcgp_runtime.dylib / cgp_runtime.dll;
        // a statically linked player (iOS, WebGL) needs "__Internal" instead.
        internal const string Library = "cgp_runtime";

        internal const uint OptsGuard = 0x43475031u; // CGP_OPTS_GUARD, "CGP1"
        internal const int ErrorMessageSize = 256;   // CGP_ERROR_MSG_SIZE

        [StructLayout(LayoutKind.Sequential)]
        internal struct Error
        {
            public int status;
            [MarshalAs(UnmanagedType.ByValArray, SizeConst = ErrorMessageSize)]
            public byte[] msg;
        }

        // cgp_parallel_for: an engine's executor for the sequence calls (run NULL: libcgp's own). The wrapper
        // leaves it zero: the runtime starts no threads, and EditSequence then runs on the calling thread.
        [StructLayout(LayoutKind.Sequential)]
        internal struct ParallelFor
        {
            public IntPtr run, user;
        }

        [StructLayout(LayoutKind.Sequential)]
        internal struct SolverOpts
        {
            public uint guard;
            public int method;
            public double penalty;
            public double weight_cap;
            public int max_rounds;
            public int max_iterations;
            public double length_scale;
            public double marker_tolerance;
            public double relative_tolerance;
            public double feature_tolerance;
            public double requested_share;
            public int exact_fixing;
            public int closed_form_linear;
            public int precondition;
            public IntPtr allocator;
            public ParallelFor parallel_for;
        }

        [StructLayout(LayoutKind.Sequential)]
        internal struct EditorOpts
        {
            public uint guard;
            public int use_guard;
            public SolverOpts solver;
            public double stretch;
            public double bend;
            public int deformer_mode;
            public int deformer_precision;
            public int vertex_type;
            public int threads;
            public IntPtr allocator;
            public ParallelFor parallel_for;
        }

        [StructLayout(LayoutKind.Sequential)]
        internal struct RigSolveOpts
        {
            public uint guard;
            public double smooth;
            public double sparsity;
            public int max_iterations;
        }

        internal const int MaxConstraints = 64; // CGP_SOLVER_MAX_CONSTRAINTS

        [StructLayout(LayoutKind.Sequential)]
        internal struct ConstraintParams
        {
            public uint guard;
            public double weight;
            public long frame_begin;
            public long frame_end;
            public double tolerance;
            public double scale;
        }

        // cgp_solve_report and cgp_editor_report: read from native memory with Marshal.PtrToStructure (the
        // fixed arrays make them non-blittable), never passed by value.
        [StructLayout(LayoutKind.Sequential)]
        internal struct SolveReport
        {
            public int method;
            public int iterations;
            public int rounds;
            public int n_constraints;
            public int n_fixed;
            public int all_met;
            public double blend;
            public double objective;
            [MarshalAs(UnmanagedType.ByValArray, SizeConst = MaxConstraints)] public double[] weight;
            [MarshalAs(UnmanagedType.ByValArray, SizeConst = MaxConstraints)] public double[] residual;
            [MarshalAs(UnmanagedType.ByValArray, SizeConst = MaxConstraints)] public double[] tolerance;
            [MarshalAs(UnmanagedType.ByValArray, SizeConst = MaxConstraints)] public int[] active;
            [MarshalAs(UnmanagedType.ByValArray, SizeConst = MaxConstraints)] public int[] exact;
            [MarshalAs(UnmanagedType.ByValArray, SizeConst = MaxConstraints)] public int[] met;
            [MarshalAs(UnmanagedType.ByValArray, SizeConst = MaxConstraints)] public double[] requested;
        }

        [StructLayout(LayoutKind.Sequential)]
        internal struct EditorReport
        {
            public double confidence;
            public double guard_factor;
            public double variance;
            public SolveReport solve;
            public double novelty;
        }

        [StructLayout(LayoutKind.Sequential)]
        internal struct RigReport
        {
            public double residual;
            public int iterations;
            public int n_free;
            public int n_lower;
            public int n_upper;
        }

        // cgp_progress_fn: called between blocks of frames on the calling thread; non-zero stops the call.
        [UnmanagedFunctionPointer(CallingConvention.Cdecl)]
        internal delegate int ProgressFn(IntPtr user, double fractionDone);

        [DllImport(Library)] internal static extern uint cgp_version();
        [DllImport(Library)] internal static extern IntPtr cgp_version_string();
        [DllImport(Library)] internal static extern IntPtr cgp_status_string(int status);

        [DllImport(Library)]
        internal static extern int cgp_style_load(byte[] utf8Path, IntPtr allocator, out IntPtr style, ref Error err);
        [DllImport(Library)]
        internal static extern int cgp_style_load_memory(byte[] data, UIntPtr size, IntPtr allocator, out IntPtr style,
                                                         ref Error err);
        [DllImport(Library, EntryPoint = "cgp_style_load_memory")]
        internal static extern int cgp_style_load_memory_ptr(IntPtr data, UIntPtr size, IntPtr allocator,
                                                             out IntPtr style, ref Error err);
        [DllImport(Library)] internal static extern void cgp_style_destroy(IntPtr style);
        [DllImport(Library)] internal static extern UIntPtr cgp_style_n_markers(StyleHandle style);
        [DllImport(Library)] internal static extern IntPtr cgp_style_source_neutral(StyleHandle style);
        [DllImport(Library)] internal static extern IntPtr cgp_style_layout_json(StyleHandle style);
        [DllImport(Library)] internal static extern double cgp_style_fps(StyleHandle style);
        [DllImport(Library)] internal static extern int cgp_style_guard_enabled(StyleHandle style);
        [DllImport(Library)] internal static extern UIntPtr cgp_style_n_source_frames(StyleHandle style);

        [DllImport(Library)]
        internal static extern int cgp_face_load(byte[] utf8Path, IntPtr allocator, out IntPtr face, ref Error err);
        [DllImport(Library)]
        internal static extern int cgp_face_load_memory(byte[] data, UIntPtr size, IntPtr allocator, out IntPtr face,
                                                        ref Error err);
        [DllImport(Library)] internal static extern void cgp_face_destroy(IntPtr face);
        [DllImport(Library)] internal static extern UIntPtr cgp_face_n_vertices(FaceHandle face);
        [DllImport(Library)] internal static extern UIntPtr cgp_face_n_markers(FaceHandle face);
        [DllImport(Library)] internal static extern int cgp_face_precision(FaceHandle face);

        [DllImport(Library)] internal static extern EditorOpts cgp_editor_opts_default();
        [DllImport(Library)]
        internal static extern int cgp_editor_create_face(StyleHandle style, FaceHandle face, double[] targetNeutral,
                                                          ref EditorOpts opts, out IntPtr editor, ref Error err);
        [DllImport(Library)]
        internal static extern int cgp_editor_create(StyleHandle style, UIntPtr nVertices, IntPtr V, UIntPtr nFaces,
                                                     IntPtr F, IntPtr markerVertices, double[] targetNeutral,
                                                     ref EditorOpts opts, out IntPtr editor, ref Error err);
        [DllImport(Library)] internal static extern void cgp_editor_destroy(IntPtr editor);
        [DllImport(Library)] internal static extern UIntPtr cgp_editor_n_markers(EditorHandle editor);
        [DllImport(Library)] internal static extern UIntPtr cgp_editor_n_vertices(EditorHandle editor);
        [DllImport(Library)] internal static extern int cgp_editor_guard_in_use(EditorHandle editor);

        // Frame and sequence calls take raw pointers: the managed layer pins arrays (GCHandle) or passes a
        // caller's native buffer (e.g. a Unity NativeArray) straight through, and checks every length first.
        [DllImport(Library)]
        internal static extern int cgp_editor_edit_frame(EditorHandle editor, long frame, IntPtr markersIn,
                                                         IntPtr markersOut, IntPtr verticesOut, IntPtr confidenceOut,
                                                         IntPtr reportOut, ref Error err);
        [DllImport(Library)]
        internal static extern int cgp_editor_edit_sequence(EditorHandle editor, long firstFrame, UIntPtr frames,
                                                            IntPtr markersIn, IntPtr markersOut, IntPtr verticesOut,
                                                            IntPtr confidenceOut, IntPtr reportsOut, int threads,
                                                            ref Error err);

        // The weights path (the inverse rig, rig.c): morph-target weights in and out.
        [DllImport(Library)] internal static extern RigSolveOpts cgp_rig_solve_opts_default();
        [DllImport(Library)]
        internal static extern int cgp_rig_create(UIntPtr nShapes, UIntPtr nMarkers, double[] deltas, double[] neutral,
                                                  double[] lower, double[] upper, IntPtr opts, out IntPtr rig,
                                                  ref Error err);
        [DllImport(Library)] internal static extern void cgp_rig_destroy(IntPtr rig);
        [DllImport(Library)] internal static extern UIntPtr cgp_rig_n_shapes(RigHandle rig);
        [DllImport(Library)] internal static extern UIntPtr cgp_rig_n_markers(RigHandle rig);
        [DllImport(Library)]
        internal static extern int cgp_editor_set_rig(EditorHandle editor, IntPtr rig, ref RigSolveOpts opts,
                                                      ref Error err);
        [DllImport(Library)]
        internal static extern int cgp_editor_set_weight_space(EditorHandle editor, int space, ref Error err);
        [DllImport(Library)]
        internal static extern int cgp_editor_edit_frame_weights(EditorHandle editor, long frame, IntPtr weightsIn,
                                                                 IntPtr weightsOut, IntPtr markersOut,
                                                                 IntPtr verticesOut, IntPtr confidenceOut,
                                                                 IntPtr reportOut, IntPtr rigReportOut, ref Error err);
        [DllImport(Library)]
        internal static extern int cgp_editor_edit_sequence_weights(EditorHandle editor, long firstFrame,
                                                                    UIntPtr frames, IntPtr weightsIn, IntPtr weightsOut,
                                                                    IntPtr markersOut, IntPtr verticesOut,
                                                                    IntPtr confidenceOut, IntPtr reportsOut,
                                                                    IntPtr rigReportsOut, int threads, ref Error err);

        // Constraints (solver.c): a list built once, set on an editor (borrowed while set).
        [DllImport(Library)] internal static extern ConstraintParams cgp_constraint_params_default();
        [DllImport(Library)]
        internal static extern int cgp_constraints_create(IntPtr allocator, out IntPtr constraints, ref Error err);
        [DllImport(Library)] internal static extern void cgp_constraints_destroy(IntPtr constraints);
        [DllImport(Library)] internal static extern UIntPtr cgp_constraints_count(ConstraintsHandle constraints);
        [DllImport(Library)]
        internal static extern int cgp_constraints_add_keep_speech(ConstraintsHandle c, ref ConstraintParams p,
                                                                   ref Error err);
        [DllImport(Library)]
        internal static extern int cgp_constraints_add_keep_expression(ConstraintsHandle c, ref ConstraintParams p,
                                                                       ref Error err);
        [DllImport(Library)]
        internal static extern int cgp_constraints_add_keep_offset(ConstraintsHandle c, int kind, double[] offset,
                                                                   UIntPtr nFeatures, ref ConstraintParams p,
                                                                   ref Error err);
        [DllImport(Library)]
        internal static extern int cgp_constraints_add_regions(ConstraintsHandle c, int[] allowed, UIntPtr nRegions,
                                                               ref ConstraintParams p, ref Error err);
        [DllImport(Library)]
        internal static extern int cgp_constraints_add_timeline(ConstraintsHandle c, long start, long end, long ease,
                                                                ref Error err);
        [DllImport(Library)]
        internal static extern int cgp_constraints_add_marker_distance(ConstraintsHandle c, UIntPtr a, UIntPtr b,
                                                                       double value, int mode,
                                                                       ref ConstraintParams p, ref Error err);
        [DllImport(Library)]
        internal static extern int cgp_constraints_add_marker_position(ConstraintsHandle c, UIntPtr marker,
                                                                       double[] target, ref ConstraintParams p,
                                                                       ref Error err);
        [DllImport(Library)]
        internal static extern int cgp_constraints_add_marker_trajectory(ConstraintsHandle c, UIntPtr marker,
                                                                         long start, UIntPtr count, double[] targets,
                                                                         ref ConstraintParams p, ref Error err);
        [DllImport(Library)]
        internal static extern int cgp_editor_set_constraints(EditorHandle editor, IntPtr constraints, ref Error err);
        [DllImport(Library)]
        internal static extern int cgp_editor_set_progress(EditorHandle editor, ProgressFn progress, IntPtr user,
                                                           ref Error err);
        [DllImport(Library)] internal static extern IntPtr cgp_style_gp(StyleHandle style);
        [DllImport(Library)] internal static extern UIntPtr cgp_gp_d_out(IntPtr gp);
        [DllImport(Library)]
        internal static extern int cgp_gp_mean_edit(IntPtr gp, double[] output, UIntPtr len, ref Error err);
        [DllImport(Library)] internal static extern IntPtr cgp_style_region_model(StyleHandle style);
        [DllImport(Library)]
        internal static extern int cgp_region_model_shape(IntPtr model, out UIntPtr nMarkers, out UIntPtr nRegions,
                                                          out UIntPtr nFeatures, ref Error err);

        internal static Error NewError()
        {
            return new Error { status = 0, msg = new byte[ErrorMessageSize] };
        }

        // NUL-terminated UTF-8, whatever the platform's ANSI code page (cgp.h takes UTF-8 paths).
        internal static byte[] Utf8Z(string s)
        {
            byte[] body = System.Text.Encoding.UTF8.GetBytes(s);
            byte[] z = new byte[body.Length + 1];
            Buffer.BlockCopy(body, 0, z, 0, body.Length);
            return z;
        }

        internal static string FromUtf8Z(IntPtr p)
        {
            if (p == IntPtr.Zero) return "";
            int n = 0;
            while (Marshal.ReadByte(p, n) != 0) n++;
            byte[] b = new byte[n];
            Marshal.Copy(p, b, 0, n);
            return System.Text.Encoding.UTF8.GetString(b);
        }
    }
}
