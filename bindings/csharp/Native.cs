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
