// libcgp for C# (Unity and other .NET engines): load a learnt editing style (saved by Python's
// cgp.StyleModel.save or cgp_style_save) and apply it to marker frames, with the optional mesh.
//
// Ownership: every native object is held by a SafeHandle (freed by Dispose or, failing that, the finaliser);
// an Editor keeps its Style alive for as long as it exists, so disposing the Style early is safe.
// Errors: a failed native call throws CgpException carrying the cgp_status (Status) and cgp_error's message;
// a wrong managed argument (null, wrong length) throws ArgumentNullException / ArgumentException naming it
// before any native call; a disposed object throws ObjectDisposedException.
// Threads: a Style is immutable and may be shared by any number of threads and editors. An Editor is used by
// one call at a time (cgp.h); a call on an Editor while another call on it is running (from that call's progress
// handler, or from another thread) gets InvalidOperationException saying which.
// EditSequence threads internally (threads argument) with results bit-identical for any thread count.
// Constraints (ConstraintSet, Constraints.cs) are set per editor; per-frame reports (FrameReport), progress and
// cancellation (SequenceOptions: IProgress<double>, CancellationToken -> OperationCanceledException) are
// options of the frame and sequence calls.
using System;
using System.Runtime.ExceptionServices;
using System.Runtime.InteropServices;
using System.Threading;
using Microsoft.Win32.SafeHandles;

namespace AOT
{
    // Unity's IL2CPP marks managed methods that native code calls back by this attribute's name (Unity's own
    // AOT.MonoPInvokeCallbackAttribute lives in UnityEngine, which this assembly does not reference).
    [AttributeUsage(AttributeTargets.Method)]
    internal sealed class MonoPInvokeCallbackAttribute : Attribute
    {
        public MonoPInvokeCallbackAttribute(Type type) { }
    }
}

namespace Cgp
{
    /// <summary>cgp_status: 0 is success, errors are negative.</summary>
    public enum CgpStatus
    {
        Ok = 0,
        InvalidArg = -1,
        NonFinite = -2,
        OutOfMemory = -3,
        NotPosDef = -4,
        NoConvergence = -5,
        Cancelled = -6,
        UninitializedOpts = -7,
        BadState = -8,
        IO = -9,
        BadFormat = -10,
        UnsupportedVersion = -11,
        Internal = -12,
    }

    /// <summary>The type of the vertices an Editor writes (cgp_vertex_type).</summary>
    public enum VertexType { Float64 = 0, Float32 = 1 }

    /// <summary>The space the weights path edits in (CGP_WEIGHT_SPACE_*; Python's Editor weight_space / StyleModel
    /// .apply(space=...)): Style, the style's own choice; Markers, the edited markers solved back to weights by the
    /// rig; Weights, the style's weight-space GP at the input weights; Both, the markers solved toward that
    /// prediction. Weights and Both need a style learnt on a rig take (its weight-space model).</summary>
    public enum WeightSpace { Style = -1, Markers = 0, Weights = 1, Both = 2 }

    /// <summary>A failed libcgp call: the status and cgp_error's readable message.</summary>
    public class CgpException : Exception
    {
        public CgpStatus Status { get; private set; }
        public CgpException(CgpStatus status, string message) : base(message) { Status = status; }

        internal static void Check(int status, ref Native.Error err)
        {
            if (status == 0) return;
            throw new CgpException((CgpStatus)status, MessageOf(status, ref err));
        }

        internal static string MessageOf(int status, ref Native.Error err)
        {
            int n = 0;
            while (n < err.msg.Length && err.msg[n] != 0) n++;
            string msg = System.Text.Encoding.UTF8.GetString(err.msg, 0, n);
            return msg.Length == 0 ? Native.FromUtf8Z(Native.cgp_status_string(status)) : msg;
        }
    }

    public sealed class StyleHandle : SafeHandleZeroOrMinusOneIsInvalid
    {
        internal StyleHandle() : base(true) { }
        internal StyleHandle(IntPtr p) : base(true) { SetHandle(p); }
        protected override bool ReleaseHandle() { Native.cgp_style_destroy(handle); return true; }
    }

    public sealed class RigHandle : SafeHandleZeroOrMinusOneIsInvalid
    {
        internal RigHandle(IntPtr p) : base(true) { SetHandle(p); }
        protected override bool ReleaseHandle() { Native.cgp_rig_destroy(handle); return true; }
    }

    public sealed class FaceHandle : SafeHandleZeroOrMinusOneIsInvalid
    {
        internal FaceHandle(IntPtr p) : base(true) { SetHandle(p); }
        protected override bool ReleaseHandle() { Native.cgp_face_destroy(handle); return true; }
    }

    public sealed class EditorHandle : SafeHandleZeroOrMinusOneIsInvalid
    {
        private StyleHandle _style; // AddRef'ed: the style must outlive the editor (cgp_editor_create)
        private FaceHandle _face;   // AddRef'ed, or null: the face must outlive it too (cgp_editor_create_face)
        internal RigHandle Rig;     // AddRef'ed while set: the editor borrows it (cgp_editor_set_rig)
        internal ConstraintsHandle Constraints; // AddRef'ed while set: borrowed too (cgp_editor_set_constraints)
        internal EditorHandle(IntPtr p, StyleHandle style, FaceHandle face) : base(true)
        {
            SetHandle(p);
            _style = style;
            _face = face;
        }
        protected override bool ReleaseHandle()
        {
            Native.cgp_editor_destroy(handle);
            _style.DangerousRelease();
            if (_face != null) _face.DangerousRelease();
            if (Rig != null) Rig.DangerousRelease();
            if (Constraints != null) Constraints.DangerousRelease();
            return true;
        }
    }

    /// <summary>Library facts.</summary>
    public static class Library
    {
        /// <summary>"major.minor.patch" of the loaded native library.</summary>
        public static string Version { get { return Native.FromUtf8Z(Native.cgp_version_string()); } }
    }

    /// <summary>A learnt editing style (cgp_style): immutable, shareable across threads.</summary>
    public sealed class Style : IDisposable
    {
        internal readonly StyleHandle Handle;
        private Style(IntPtr p) { Handle = new StyleHandle(p); }

        /// <summary>Loads a style file (.cgps). Throws CgpException (IO, BadFormat, UnsupportedVersion, ...).</summary>
        public static Style Load(string path)
        {
            if (path == null) throw new ArgumentNullException("path");
            var err = Native.NewError();
            IntPtr p;
            int st = Native.cgp_style_load(Native.Utf8Z(path), IntPtr.Zero, out p, ref err);
            CgpException.Check(st, ref err);
            return new Style(p);
        }

        /// <summary>Loads a style from the bytes of a style file (an engine's own asset, e.g. a TextAsset's bytes).</summary>
        public static Style FromBytes(byte[] data)
        {
            if (data == null) throw new ArgumentNullException("data");
            var err = Native.NewError();
            IntPtr p;
            int st = Native.cgp_style_load_memory(data, (UIntPtr)(ulong)data.LongLength, IntPtr.Zero, out p, ref err);
            CgpException.Check(st, ref err);
            return new Style(p);
        }

        /// <summary>Loads a style from `size` bytes at a native address (e.g. a NativeArray's buffer).</summary>
        public static Style FromMemory(IntPtr data, long size)
        {
            if (data == IntPtr.Zero) throw new ArgumentNullException("data");
            if (size < 0) throw new ArgumentOutOfRangeException("size", "size must be >= 0");
            var err = Native.NewError();
            IntPtr p;
            int st = Native.cgp_style_load_memory_ptr(data, (UIntPtr)(ulong)size, IntPtr.Zero, out p, ref err);
            CgpException.Check(st, ref err);
            return new Style(p);
        }

        private bool _disposed; // the handle itself stays open while editors made from it live

        internal StyleHandle Live
        {
            get { if (_disposed || Handle.IsClosed) throw new ObjectDisposedException("Style"); return Handle; }
        }

        /// <summary>M, the markers of the style's layout (a frame is M x 3 values).</summary>
        public int MarkerCount { get { return (int)(ulong)Native.cgp_style_n_markers(Live); } }
        public double Fps { get { return Native.cgp_style_fps(Live); } }
        public bool GuardEnabled { get { return Native.cgp_style_guard_enabled(Live) != 0; } }
        public int SourceFrameCount { get { return (int)(ulong)Native.cgp_style_n_source_frames(Live); } }
        /// <summary>The marker layout as JSON (names, regions, roles); "" when none was saved.</summary>
        public string LayoutJson { get { return Native.FromUtf8Z(Native.cgp_style_layout_json(Live)); } }

        /// <summary>The source face's neutral markers, M x 3 row-major (a copy).</summary>
        public double[] SourceNeutral
        {
            get
            {
                var h = Live;
                var a = new double[MarkerCount * 3];
                Marshal.Copy(Native.cgp_style_source_neutral(h), a, 0, a.Length);
                return a;
            }
        }

        public void Dispose() { _disposed = true; Handle.Dispose(); }
    }

    /// <summary>A linear blendshape rig seen at the markers (cgp_rig): markers(w) = neutral + sum_k w_k deltas_k,
    /// per-shape bounds lower_k &lt;= w_k &lt;= upper_k. Immutable; shareable across threads and editors.</summary>
    public sealed class Rig : IDisposable
    {
        internal readonly RigHandle Handle;
        private bool _disposed;

        /// <summary>deltas: shapes x M x 3 (each shape's marker offsets from the neutral, contiguous per shape);
        /// neutral: M x 3; lower / upper: `shapes` bounds each (null: 0 / 1).</summary>
        public Rig(int shapes, double[] deltas, double[] neutral, double[] lower = null, double[] upper = null)
        {
            if (shapes < 1) throw new ArgumentOutOfRangeException("shapes", "shapes must be >= 1");
            if (neutral == null) throw new ArgumentNullException("neutral");
            if (deltas == null) throw new ArgumentNullException("deltas");
            if (neutral.Length == 0 || neutral.Length % 3 != 0)
                throw new ArgumentException("neutral must hold M x 3 values (M >= 1)", "neutral");
            long m = neutral.Length / 3;
            if (deltas.LongLength != shapes * m * 3)
                throw new ArgumentException(string.Format("deltas must hold shapes x M x 3 = {0} values, not {1}",
                                                          shapes * m * 3, deltas.LongLength), "deltas");
            if (lower != null && lower.Length != shapes)
                throw new ArgumentException("lower must hold one bound per shape", "lower");
            if (upper != null && upper.Length != shapes)
                throw new ArgumentException("upper must hold one bound per shape", "upper");
            var err = Native.NewError();
            IntPtr p;
            int st = Native.cgp_rig_create((UIntPtr)(ulong)shapes, (UIntPtr)(ulong)m, deltas, neutral, lower, upper,
                                           IntPtr.Zero, out p, ref err);
            CgpException.Check(st, ref err);
            Handle = new RigHandle(p);
        }

        internal RigHandle Live
        {
            get { if (_disposed || Handle.IsClosed) throw new ObjectDisposedException("Rig"); return Handle; }
        }

        public int ShapeCount { get { return (int)(ulong)Native.cgp_rig_n_shapes(Live); } }
        public int MarkerCount { get { return (int)(ulong)Native.cgp_rig_n_markers(Live); } }

        public void Dispose() { _disposed = true; Handle.Dispose(); }
    }

    /// <summary>A face file (cgp_face, .cgpf): a rest mesh with its thin-shell deformer's precomputed basis,
    /// written by the authoring library (cgp_face_save); what an Editor deforms the mesh with in the runtime,
    /// which never factorises. Read-only; shareable by editors on any threads.</summary>
    public sealed class Face : IDisposable
    {
        internal readonly FaceHandle Handle;
        private bool _disposed;
        private Face(IntPtr p) { Handle = new FaceHandle(p); }

        /// <summary>Loads a face file. Throws CgpException (IO, BadFormat, UnsupportedVersion, ...).</summary>
        public static Face Load(string path)
        {
            if (path == null) throw new ArgumentNullException("path");
            var err = Native.NewError();
            IntPtr p;
            int st = Native.cgp_face_load(Native.Utf8Z(path), IntPtr.Zero, out p, ref err);
            CgpException.Check(st, ref err);
            return new Face(p);
        }

        /// <summary>Loads a face from the bytes of a face file (an engine's own asset).</summary>
        public static Face FromBytes(byte[] data)
        {
            if (data == null) throw new ArgumentNullException("data");
            var err = Native.NewError();
            IntPtr p;
            int st = Native.cgp_face_load_memory(data, (UIntPtr)(ulong)data.LongLength, IntPtr.Zero, out p, ref err);
            CgpException.Check(st, ref err);
            return new Face(p);
        }

        internal FaceHandle Live
        {
            get { if (_disposed || Handle.IsClosed) throw new ObjectDisposedException("Face"); return Handle; }
        }

        public int VertexCount { get { return (int)(ulong)Native.cgp_face_n_vertices(Live); } }
        public int MarkerCount { get { return (int)(ulong)Native.cgp_face_n_markers(Live); } }

        public void Dispose() { _disposed = true; Handle.Dispose(); }
    }

    /// <summary>Options of an Editor (cgp_editor_opts); unset fields keep the library's defaults.</summary>
    public sealed class EditorOptions
    {
        /// <summary>null: the style's setting; true / false: the confidence guard on / off.</summary>
        public bool? UseGuard;
        /// <summary>Threads of EditSequence (0 = all cores); scratch for this many is made at create.</summary>
        public int Threads;
        /// <summary>Float32 for engine meshes (then pass float[] vertices), Float64 by default.</summary>
        public VertexType VertexType = VertexType.Float64;
        /// <summary>Penalty P of Eq. 7 for constraints (null: the default 50).</summary>
        public double? Penalty;

        internal Native.EditorOpts ToNative()
        {
            var o = Native.cgp_editor_opts_default();
            o.use_guard = UseGuard.HasValue ? (UseGuard.Value ? 1 : 0) : -1;
            if (Threads < 0) throw new ArgumentOutOfRangeException("Threads", "Threads must be >= 0");
            o.threads = Threads;
            o.vertex_type = (int)VertexType;
            if (Penalty.HasValue) o.solver.penalty = Penalty.Value;
            return o;
        }
    }

    /// <summary>Applies a style to frames of markers (cgp_editor): retarget, encode, GP, guard, decode, mesh.</summary>
    public sealed class Editor : IDisposable
    {
        private readonly EditorHandle _handle;
        private readonly int _markers, _vertices;
        private readonly VertexType _vertexType;
        private int _busy;  // 1 while a call runs: the C editor's scratch serves one call at a time
        private int _owner; // the managed thread id of the running call (0: none), to say who re-entered

        /// <summary>An editor for markers only. targetNeutral: M x 3 neutral markers of the face being edited
        /// (null: the style's own face).</summary>
        public Editor(Style style, double[] targetNeutral = null, EditorOptions options = null)
            : this(style, null, targetNeutral, options) { }

        /// <summary>An editor that also writes the mesh, deformed by a face file's basis (null: markers only).
        /// The face must have been made for this style's layout (else CgpException InvalidArg).</summary>
        public Editor(Style style, Face face, double[] targetNeutral, EditorOptions options = null)
        {
            if (style == null) throw new ArgumentNullException("style");
            int m = style.MarkerCount; // throws ObjectDisposedException for a disposed style
            if (face != null && face.Live == null) throw new ObjectDisposedException("Face");
            if (targetNeutral != null && targetNeutral.Length != m * 3)
                throw new ArgumentException(string.Format("targetNeutral must hold M x 3 = {0} values, not {1}",
                                                          m * 3, targetNeutral.Length), "targetNeutral");
            var opts = (options ?? new EditorOptions()).ToNative();
            var err = Native.NewError();
            IntPtr p;
            bool styleAdded = false, faceAdded = false;
            try
            {
                style.Handle.DangerousAddRef(ref styleAdded);
                if (face != null) face.Handle.DangerousAddRef(ref faceAdded);
                int st = face == null
                    ? Native.cgp_editor_create(style.Handle, UIntPtr.Zero, IntPtr.Zero, UIntPtr.Zero, IntPtr.Zero,
                                               IntPtr.Zero, targetNeutral, ref opts, out p, ref err)
                    : Native.cgp_editor_create_face(style.Handle, face.Handle, targetNeutral, ref opts, out p, ref err);
                CgpException.Check(st, ref err);
            }
            catch
            {
                if (styleAdded) style.Handle.DangerousRelease();
                if (faceAdded) face.Handle.DangerousRelease();
                throw;
            }
            _handle = new EditorHandle(p, style.Handle, face == null ? null : face.Handle);
            _markers = (int)(ulong)Native.cgp_editor_n_markers(_handle);
            _vertices = (int)(ulong)Native.cgp_editor_n_vertices(_handle);
            _vertexType = (VertexType)opts.vertex_type;
        }

        public int MarkerCount { get { return _markers; } }
        /// <summary>Vertices of the rest mesh (0 for a markers-only editor).</summary>
        public int VertexCount { get { return _vertices; } }
        public VertexType VertexType { get { return _vertexType; } }
        public bool GuardInUse { get { Enter(); try { return Native.cgp_editor_guard_in_use(_handle) != 0; } finally { Leave(); } } }

        /// <summary>One frame: markersIn / markersOut M x 3 (may be the same array); returns the confidence.</summary>
        public double EditFrame(long frame, double[] markersIn, double[] markersOut)
        {
            return EditFrame(frame, markersIn, markersOut, (Array)null);
        }

        /// <summary>One frame with the mesh: verticesOut n x 3 (double[] or float[] as VertexType says).</summary>
        public double EditFrame(long frame, double[] markersIn, double[] markersOut, Array verticesOut)
        {
            FrameReport unused;
            return Frame(frame, markersIn, markersOut, verticesOut, false, out unused);
        }

        /// <summary>One frame with its report (confidence, guard, variance, novelty, the solver's residuals);
        /// verticesOut null or n x 3 as EditFrame. Returns the confidence.</summary>
        public double EditFrame(long frame, double[] markersIn, double[] markersOut, Array verticesOut,
                                out FrameReport report)
        {
            return Frame(frame, markersIn, markersOut, verticesOut, true, out report);
        }

        private double Frame(long frame, double[] markersIn, double[] markersOut, Array verticesOut, bool withReport,
                             out FrameReport report)
        {
            CheckArray(markersIn, "markersIn", (long)_markers * 3);
            CheckArray(markersOut, "markersOut", (long)_markers * 3);
            CheckVertices(verticesOut, 1);
            var conf = new double[1];
            IntPtr rep = withReport ? Marshal.AllocHGlobal(FrameReport.NativeSize) : IntPtr.Zero;
            try
            {
                using (var pin = new Pins(markersIn, markersOut, verticesOut, conf))
                {
                    var err = Native.NewError();
                    Enter();
                    try
                    {
                        int st = Native.cgp_editor_edit_frame(_handle, frame, pin[0], pin[1], pin[2], pin[3], rep,
                                                              ref err);
                        CgpException.Check(st, ref err);
                    }
                    finally { Leave(); }
                }
                report = withReport ? FrameReport.Read(rep, IntPtr.Zero, 1)[0] : null;
            }
            finally { if (withReport) Marshal.FreeHGlobal(rep); }
            return conf[0];
        }

        /// <summary>One frame on native buffers (e.g. NativeArray pointers); lengths as EditFrame's arrays,
        /// verticesOut and confidenceOut may be IntPtr.Zero. The caller guarantees the sizes.</summary>
        public void EditFrame(long frame, IntPtr markersIn, IntPtr markersOut, IntPtr verticesOut, IntPtr confidenceOut)
        {
            if (markersIn == IntPtr.Zero) throw new ArgumentNullException("markersIn");
            if (markersOut == IntPtr.Zero) throw new ArgumentNullException("markersOut");
            var err = Native.NewError();
            Enter();
            try
            {
                int st = Native.cgp_editor_edit_frame(_handle, frame, markersIn, markersOut, verticesOut, confidenceOut,
                                                      IntPtr.Zero, ref err);
                CgpException.Check(st, ref err);
            }
            finally { Leave(); }
        }

        /// <summary>`frames` frames: markersIn / markersOut frames x M x 3, confidenceOut null or `frames` values,
        /// verticesOut null or frames x n x 3 (double[] or float[]); frame i has index firstFrame + i. threads: 0 =
        /// the editor's EditorOptions.Threads. Bit-identical to EditFrame frame by frame.</summary>
        public void EditSequence(long firstFrame, int frames, double[] markersIn, double[] markersOut,
                                 double[] confidenceOut = null, Array verticesOut = null, int threads = 0)
        {
            if (threads < 0) throw new ArgumentOutOfRangeException("threads", "threads must be >= 0");
            EditSequence(firstFrame, frames, markersIn, markersOut, confidenceOut, verticesOut,
                         new SequenceOptions { Threads = threads });
        }

        /// <summary>EditSequence with options: per-frame reports (returned; null unless options.Reports),
        /// progress and cancellation (OperationCanceledException; the outputs are then unspecified), threads.
        /// confidenceOut and verticesOut may be null.</summary>
        public FrameReport[] EditSequence(long firstFrame, int frames, double[] markersIn, double[] markersOut,
                                          double[] confidenceOut, Array verticesOut, SequenceOptions options)
        {
            if (frames < 0) throw new ArgumentOutOfRangeException("frames", "frames must be >= 0");
            CheckArray(markersIn, "markersIn", (long)frames * _markers * 3);
            CheckArray(markersOut, "markersOut", (long)frames * _markers * 3);
            if (confidenceOut != null) CheckArray(confidenceOut, "confidenceOut", frames);
            CheckVertices(verticesOut, frames);
            var o = options ?? new SequenceOptions();
            if (o.Threads < 0) throw new ArgumentOutOfRangeException("options", "options.Threads must be >= 0");
            using (var pin = new Pins(markersIn, markersOut, verticesOut, confidenceOut))
                return Sequence(frames, o, false, (IntPtr reports, IntPtr rigReports, ref Native.Error err) =>
                    Native.cgp_editor_edit_sequence(_handle, firstFrame, (UIntPtr)(ulong)frames, pin[0], pin[1], pin[2],
                                                    pin[3], reports, o.Threads, ref err));
        }

        /// <summary>EditSequence on native buffers (sizes as the array overload; the caller guarantees them).</summary>
        public void EditSequence(long firstFrame, int frames, IntPtr markersIn, IntPtr markersOut, IntPtr verticesOut,
                                 IntPtr confidenceOut, int threads = 0)
        {
            if (frames < 0) throw new ArgumentOutOfRangeException("frames", "frames must be >= 0");
            if (threads < 0) throw new ArgumentOutOfRangeException("threads", "threads must be >= 0");
            if (markersIn == IntPtr.Zero) throw new ArgumentNullException("markersIn");
            if (markersOut == IntPtr.Zero) throw new ArgumentNullException("markersOut");
            var err = Native.NewError();
            Enter();
            try
            {
                int st = Native.cgp_editor_edit_sequence(_handle, firstFrame, (UIntPtr)(ulong)frames, markersIn,
                                                         markersOut, verticesOut, confidenceOut, IntPtr.Zero, threads,
                                                         ref err);
                CgpException.Check(st, ref err);
            }
            finally { Leave(); }
        }

        // ---- the weights path: an engine whose face is driven by morph-target weights ----

        private int _shapes; // K of the rig set (0: none)

        /// <summary>Drives the editor by a rig's weights (cgp_editor_set_rig): each frame's weights go through the
        /// rig to markers, through the edit, and are solved back to weights (bounded least squares, `sparsity`
        /// an L1 weight >= 0). The rig must have the style's M markers in the layout's order; create the editor
        /// with targetNeutral = the rig's neutral markers. The editor keeps the rig alive; null removes it.</summary>
        public void SetRig(Rig rig, double sparsity = 0.0)
        {
            if (rig != null && rig.MarkerCount != _markers)
                throw new ArgumentException(string.Format("rig has {0} markers, the style {1}", rig.MarkerCount,
                                                          _markers), "rig");
            var opts = Native.cgp_rig_solve_opts_default();
            opts.sparsity = sparsity;
            Enter();
            try
            {
                Borrow(rig == null ? null : rig.Live, (IntPtr p, ref Native.Error err) =>
                    Native.cgp_editor_set_rig(_handle, p, ref opts, ref err));
                if (_handle.Rig != null) _handle.Rig.DangerousRelease();
                _handle.Rig = rig == null ? null : rig.Handle;
                _shapes = rig == null ? 0 : rig.ShapeCount;
            }
            finally { Leave(); }
        }

        /// <summary>The space EditFrameWeights / EditSequenceWeights edit in (cgp_editor_set_weight_space; the
        /// default, WeightSpace.Style, is the style's saved choice). Weights and Both throw CgpException
        /// (BadState) for a style without a weight-space model and (InvalidArg) for a rig of another shape count
        /// than the style's; the editor keeps its previous space then. Markers output stays the marker-space
        /// edit in every space. Before or after SetRig (which checks the rig against it).</summary>
        public void SetWeightSpace(WeightSpace space)
        {
            if (!Enum.IsDefined(typeof(WeightSpace), space))
                throw new ArgumentOutOfRangeException("space", space, "not a WeightSpace");
            var err = Native.NewError();
            Enter();
            try
            {
                int st = Native.cgp_editor_set_weight_space(_handle, (int)space, ref err);
                CgpException.Check(st, ref err);
            }
            finally { Leave(); }
        }

        /// <summary>One frame of weights: weightsIn K (any values) -> weightsOut K (within the rig's bounds);
        /// markersOut (M x 3) and verticesOut may be null. Returns the confidence.</summary>
        public double EditFrameWeights(long frame, double[] weightsIn, double[] weightsOut, double[] markersOut = null,
                                       Array verticesOut = null)
        {
            FrameReport unused;
            return FrameWeights(frame, weightsIn, weightsOut, markersOut, verticesOut, false, out unused);
        }

        /// <summary>EditFrameWeights with the frame's report (FrameReport.Rig: the weight solve's residual).</summary>
        public double EditFrameWeights(long frame, double[] weightsIn, double[] weightsOut, double[] markersOut,
                                       Array verticesOut, out FrameReport report)
        {
            return FrameWeights(frame, weightsIn, weightsOut, markersOut, verticesOut, true, out report);
        }

        private double FrameWeights(long frame, double[] weightsIn, double[] weightsOut, double[] markersOut,
                                    Array verticesOut, bool withReport, out FrameReport report)
        {
            if (_shapes == 0) throw new InvalidOperationException("EditFrameWeights needs a rig: call SetRig first");
            CheckArray(weightsIn, "weightsIn", _shapes);
            CheckArray(weightsOut, "weightsOut", _shapes);
            if (markersOut != null) CheckArray(markersOut, "markersOut", (long)_markers * 3);
            CheckVertices(verticesOut, 1);
            var conf = new double[1];
            IntPtr rep = withReport ? Marshal.AllocHGlobal(FrameReport.NativeSize + FrameReport.RigNativeSize) : IntPtr.Zero;
            try
            {
                IntPtr rig = withReport ? new IntPtr(rep.ToInt64() + FrameReport.NativeSize) : IntPtr.Zero;
                using (var pin = new Pins(weightsIn, weightsOut, markersOut, verticesOut, conf))
                {
                    var err = Native.NewError();
                    Enter();
                    try
                    {
                        int st = Native.cgp_editor_edit_frame_weights(_handle, frame, pin[0], pin[1], pin[2], pin[3],
                                                                      pin[4], rep, rig, ref err);
                        CgpException.Check(st, ref err);
                    }
                    finally { Leave(); }
                }
                report = withReport ? FrameReport.Read(rep, rig, 1)[0] : null;
            }
            finally { if (withReport) Marshal.FreeHGlobal(rep); }
            return conf[0];
        }

        /// <summary>EditSequenceWeights with options (reports with FrameReport.Rig, progress, cancellation,
        /// threads) as EditSequence's; markersOut / confidenceOut / verticesOut may be null.</summary>
        public FrameReport[] EditSequenceWeights(long firstFrame, int frames, double[] weightsIn, double[] weightsOut,
                                                 double[] markersOut, double[] confidenceOut, Array verticesOut,
                                                 SequenceOptions options)
        {
            if (_shapes == 0) throw new InvalidOperationException("EditSequenceWeights needs a rig: call SetRig first");
            if (frames < 0) throw new ArgumentOutOfRangeException("frames", "frames must be >= 0");
            CheckArray(weightsIn, "weightsIn", (long)frames * _shapes);
            CheckArray(weightsOut, "weightsOut", (long)frames * _shapes);
            if (markersOut != null) CheckArray(markersOut, "markersOut", (long)frames * _markers * 3);
            if (confidenceOut != null) CheckArray(confidenceOut, "confidenceOut", frames);
            if (verticesOut != null && markersOut == null)
                throw new ArgumentException("verticesOut needs markersOut", "markersOut");
            CheckVertices(verticesOut, frames);
            var o = options ?? new SequenceOptions();
            if (o.Threads < 0) throw new ArgumentOutOfRangeException("options", "options.Threads must be >= 0");
            using (var pin = new Pins(weightsIn, weightsOut, markersOut, verticesOut, confidenceOut))
                return Sequence(frames, o, true, (IntPtr reports, IntPtr rigReports, ref Native.Error err) =>
                    Native.cgp_editor_edit_sequence_weights(_handle, firstFrame, (UIntPtr)(ulong)frames, pin[0], pin[1],
                                                            pin[2], pin[3], pin[4], reports, rigReports, o.Threads,
                                                            ref err));
        }

        // ---- constraints ----

        private ConstraintSet _constraints;

        /// <summary>The constraints applied to every later frame (null: none). The set must be of this
        /// style's layout; the editor keeps it alive and frozen (no Add*) until another set (or null) replaces
        /// it or the editor is disposed (an editor left to the finaliser leaves the set frozen). Throws CgpException (InvalidArg naming the constraint) when a marker or
        /// region index does not fit the style; the previous set then stays.</summary>
        public void SetConstraints(ConstraintSet constraints)
        {
            Enter();
            try
            {
                Borrow(constraints == null ? null : constraints.Live, (IntPtr p, ref Native.Error err) =>
                    Native.cgp_editor_set_constraints(_handle, p, ref err));
                if (constraints != null) Interlocked.Increment(ref constraints.Users);
                DropConstraints();
                _constraints = constraints;
                _handle.Constraints = constraints == null ? null : constraints.Handle;
            }
            finally { Leave(); }
        }

        private delegate int BorrowCall(IntPtr handle, ref Native.Error err);

        // Calls `set` with h's pointer (IntPtr.Zero for null) holding a reference on h: kept when the call succeeds
        // (the editor borrows the object; released when replaced or at the editor's release), dropped when it fails.
        private static void Borrow(SafeHandle h, BorrowCall set)
        {
            var err = Native.NewError();
            bool added = false;
            if (h != null) h.DangerousAddRef(ref added);
            int st;
            try { st = set(h == null ? IntPtr.Zero : h.DangerousGetHandle(), ref err); }
            catch
            {
                if (added) h.DangerousRelease();
                throw;
            }
            if (st != 0)
            {
                if (added) h.DangerousRelease();
                CgpException.Check(st, ref err);
            }
        }

        /// <summary>The set in use (null: none).</summary>
        public ConstraintSet Constraints { get { return _constraints; } }

        private void DropConstraints()
        {
            if (_constraints == null) return;
            Interlocked.Decrement(ref _constraints.Users);
            _handle.Constraints.DangerousRelease();
            _handle.Constraints = null;
            _constraints = null;
        }

        // ---- the sequence calls' reports, progress and cancellation ----

        private delegate int SequenceCall(IntPtr reports, IntPtr rigReports, ref Native.Error err);

        private sealed class ProgressState
        {
            public IProgress<double> Progress;
            public CancellationToken Token;
            public ExceptionDispatchInfo Error; // thrown by Progress.Report: stops the call, rethrown after it
        }

        // One static callback for every editor (IL2CPP can only call back static methods); its state travels in
        // the user pointer (a GCHandle), so nothing global is mutable.
        private static readonly Native.ProgressFn ProgressThunk = OnProgress;

        [AOT.MonoPInvokeCallback(typeof(Native.ProgressFn))]
        private static int OnProgress(IntPtr user, double fraction)
        {
            var state = (ProgressState)GCHandle.FromIntPtr(user).Target;
            try
            {
                if (state.Progress != null) state.Progress.Report(fraction);
                return state.Token.IsCancellationRequested ? 1 : 0;
            }
            catch (Exception e) // never across the native frames
            {
                state.Error = ExceptionDispatchInfo.Capture(e);
                return 1;
            }
        }

        private FrameReport[] Sequence(int frames, SequenceOptions o, bool weights, SequenceCall call)
        {
            o.Cancellation.ThrowIfCancellationRequested();
            bool watch = o.Progress != null || o.Cancellation.CanBeCanceled;
            IntPtr reports = IntPtr.Zero, rigReports = IntPtr.Zero;
            var state = new ProgressState { Progress = o.Progress, Token = o.Cancellation };
            GCHandle stateHandle = default(GCHandle);
            var err = Native.NewError();
            Enter();
            try
            {
                if (o.Reports)
                {
                    long per = FrameReport.NativeSize + (weights ? FrameReport.RigNativeSize : 0);
                    reports = Marshal.AllocHGlobal(new IntPtr(Math.Max(1L, frames * per)));
                    if (weights) rigReports = new IntPtr(reports.ToInt64() + (long)frames * FrameReport.NativeSize);
                }
                if (watch)
                {
                    stateHandle = GCHandle.Alloc(state);
                    CgpException.Check(Native.cgp_editor_set_progress(_handle, ProgressThunk,
                                                                      GCHandle.ToIntPtr(stateHandle), ref err), ref err);
                }
                int st;
                try { st = call(reports, rigReports, ref err); }
                finally
                {
                    if (watch)
                    {
                        var e2 = Native.NewError();
                        Native.cgp_editor_set_progress(_handle, null, IntPtr.Zero, ref e2);
                    }
                }
                if (state.Error != null) state.Error.Throw();
                if (st == (int)CgpStatus.Cancelled)
                    throw new OperationCanceledException(CgpException.MessageOf(st, ref err), o.Cancellation);
                CgpException.Check(st, ref err);
                return o.Reports ? FrameReport.Read(reports, rigReports, frames) : null;
            }
            finally
            {
                Leave();
                if (stateHandle.IsAllocated) stateHandle.Free();
                if (reports != IntPtr.Zero) Marshal.FreeHGlobal(reports);
                GC.KeepAlive(state);
            }
        }

        /// <summary>`frames` frames of weights: weightsIn / weightsOut frames x K; markersOut null or frames x M x 3;
        /// confidenceOut null or `frames` values; verticesOut null or frames x n x 3 (needs markersOut). Threaded
        /// as EditSequence, bit-identical to EditFrameWeights frame by frame.</summary>
        public void EditSequenceWeights(long firstFrame, int frames, double[] weightsIn, double[] weightsOut,
                                        double[] markersOut = null, double[] confidenceOut = null,
                                        Array verticesOut = null, int threads = 0)
        {
            if (threads < 0) throw new ArgumentOutOfRangeException("threads", "threads must be >= 0");
            EditSequenceWeights(firstFrame, frames, weightsIn, weightsOut, markersOut, confidenceOut, verticesOut,
                                new SequenceOptions { Threads = threads });
        }

        public void Dispose()
        {
            if (_handle.IsClosed) return;
            if (_constraints != null) Interlocked.Decrement(ref _constraints.Users); // the handle releases its ref
            _constraints = null;
            _handle.Dispose();
        }

        private void Enter()
        {
            if (_handle.IsClosed) throw new ObjectDisposedException("Editor");
            int me = Environment.CurrentManagedThreadId;
            if (Interlocked.CompareExchange(ref _busy, 1, 0) != 0)
            {
                // the same words as the C editor's refusal ("called from its own progress callback"), plus the
                // other case a managed host has: a second thread
                if (Volatile.Read(ref _owner) == me)
                    throw new InvalidOperationException("Editor: called while another call on this Editor was " +
                        "running on the same thread (from its progress handler); call it after that call returns");
                throw new InvalidOperationException("Editor: called from another thread while a call on this " +
                    "Editor was running; an Editor runs one call at a time: make one Editor per thread");
            }
            Volatile.Write(ref _owner, me);
        }

        private void Leave()
        {
            Volatile.Write(ref _owner, 0);
            Interlocked.Exchange(ref _busy, 0);
        }

        private static void CheckArray(double[] a, string name, long expected)
        {
            if (a == null) throw new ArgumentNullException(name);
            if (a.LongLength != expected)
                throw new ArgumentException(string.Format("{0} must hold {1} values, not {2}", name, expected,
                                                          a.LongLength), name);
        }

        private void CheckVertices(Array v, long frames)
        {
            if (v == null) return;
            if (_vertices == 0)
                throw new ArgumentException("verticesOut must be null: this editor has no face (mesh)", "verticesOut");
            Type want = _vertexType == VertexType.Float32 ? typeof(float[]) : typeof(double[]);
            if (v.GetType() != want)
                throw new ArgumentException(string.Format("verticesOut must be {0} (the editor's VertexType is {1})",
                                                          want.Name, _vertexType), "verticesOut");
            long expected = frames * _vertices * 3;
            if (v.LongLength != expected)
                throw new ArgumentException(string.Format("verticesOut must hold {0} values, not {1}", expected,
                                                          v.LongLength), "verticesOut");
        }

        // Pins managed arrays for the duration of one native call (null entries give IntPtr.Zero).
        private sealed class Pins : IDisposable
        {
            private readonly GCHandle[] _h;
            public Pins(params Array[] arrays)
            {
                _h = new GCHandle[arrays.Length];
                for (int i = 0; i < arrays.Length; i++)
                    if (arrays[i] != null) _h[i] = GCHandle.Alloc(arrays[i], GCHandleType.Pinned);
            }
            public IntPtr this[int i] { get { return _h[i].IsAllocated ? _h[i].AddrOfPinnedObject() : IntPtr.Zero; } }
            public void Dispose() { foreach (var h in _h) if (h.IsAllocated) h.Free(); }
        }
    }
}
