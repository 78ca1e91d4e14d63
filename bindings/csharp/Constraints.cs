// libcgp for C#: the runtime's multi-level constraints (paper section 3.3; cgp_constraints_* of cgp.h), the
// per-frame reports (cgp_editor_report, cgp_solve_report, cgp_rig_report) and the options of the sequence
// calls (reports, progress, cancellation).
//
// A ConstraintSet is built for one style (marker names, layout roles and regions come from the style's
// layout JSON, as Python's cgp.MouthWidth etc. find them), then set on any number of editors of that style's
// layout (Editor.SetConstraints). While an editor uses it the set is frozen (an Add* throws
// InvalidOperationException): the C editor borrows the list, it does not copy it.
using System;
using System.Collections.Generic;
using System.Globalization;
using System.Runtime.InteropServices;
using System.Text;
using System.Threading;
using Microsoft.Win32.SafeHandles;

namespace Cgp
{
    public sealed class ConstraintsHandle : SafeHandleZeroOrMinusOneIsInvalid
    {
        internal ConstraintsHandle(IntPtr p) : base(true) { SetHandle(p); }
        protected override bool ReleaseHandle() { Native.cgp_constraints_destroy(handle); return true; }
    }

    /// <summary>Which eye or brow (the subject's own side), as Python's side="left" / "right".</summary>
    public enum Side { Left, Right }

    /// <summary>What the solver ran for a frame (cgp_solver_method).</summary>
    public enum SolverMethod { LM = 0, Slsqp = 1, Hard = 2, ClosedForm = 3, None = 4 }

    /// <summary>A list of constraints for one style's layout (cgp_constraints). Every Add* validates its
    /// arguments (managed checks name the argument; the library's checks throw CgpException) and appends one
    /// constraint, or throws and leaves the set unchanged. weight (>= 0, 0 disables) and the half-open frame
    /// range [frameBegin, frameEnd) are those of Python's weight= and frames=; frameEnd = Frames.End: every
    /// frame from frameBegin on. Frame indices are those passed to EditFrame / EditSequence.</summary>
    public sealed class ConstraintSet : IDisposable
    {
        /// <summary>The most constraints a set holds (CGP_SOLVER_MAX_CONSTRAINTS).</summary>
        public const int MaxCount = Native.MaxConstraints;

        internal readonly ConstraintsHandle Handle;
        private readonly string[] _names;
        private readonly Dictionary<string, string> _roles;
        private readonly string[] _regions;
        private readonly double[] _meanEdit;  // the style's mean edit (offset="style" of KeepSpeech/KeepExpression)
        private readonly CgpException _meanEditError; // why it has none (thrown by an Add* that needs it)
        private readonly int _features;
        private readonly int _markerCount;
        private readonly List<string> _kinds = new List<string>();
        internal int Users; // editors that have this set: it is frozen while > 0 (the editor borrows the list)
        private bool _disposed;

        /// <summary>An empty set for `style`'s layout (the style is only read here; it may be disposed later).</summary>
        public ConstraintSet(Style style)
        {
            if (style == null) throw new ArgumentNullException("style");
            var h = style.Live;
            var err = Native.NewError();
            UIntPtr m, r, d;
            CgpException.Check(Native.cgp_region_model_shape(Native.cgp_style_region_model(h), out m, out r, out d,
                                                             ref err), ref err);
            _features = (int)(ulong)d;
            int regions = (int)(ulong)r;
            try { _meanEdit = MeanEdit(h, _features); }
            catch (CgpException e) { _meanEditError = e; } // only styleOffset needs it
            _markerCount = style.MarkerCount;
            ReadLayout(style.LayoutJson, _markerCount, regions, out _names, out _roles, out _regions);
            IntPtr p;
            CgpException.Check(Native.cgp_constraints_create(IntPtr.Zero, out p, ref err), ref err);
            Handle = new ConstraintsHandle(p);
        }

        /// <summary>Constraints in the set.</summary>
        public int Count { get { return (int)(ulong)Native.cgp_constraints_count(Live); } }
        /// <summary>The kind of each constraint, in order ("MouthWidth", "MarkerPosition", ...): the report's
        /// per-constraint arrays are indexed like this list.</summary>
        public IList<string> Kinds { get { return _kinds.AsReadOnly(); } }
        /// <summary>Marker names of the style's layout (empty when the style was saved without one).</summary>
        public IList<string> MarkerNames { get { return Array.AsReadOnly(_names); } }
        /// <summary>The region model's regions in feature order (what AddRegions names).</summary>
        public IList<string> RegionNames { get { return Array.AsReadOnly(_regions); } }

        /// <summary>The marker index of a layout name (ArgumentException naming `argument` when unknown).</summary>
        public int MarkerIndex(string name, string argument = "name")
        {
            if (name == null) throw new ArgumentNullException(argument);
            int i = Array.IndexOf(_names, name);
            if (i < 0)
                throw new ArgumentException(string.Format("unknown marker '{0}' (the style's layout has {1} markers{2})",
                                                          name, _names.Length,
                                                          _names.Length == 0 ? ", saved without names" : ""), argument);
            return i;
        }

        /// <summary>The marker index of a layout role (mouth_corner_left, eye_upper_right, ...).</summary>
        public int RoleIndex(string role)
        {
            string name;
            if (role == null || !_roles.TryGetValue(role, out name))
                throw new ArgumentException(string.Format("the marker layout has no role '{0}' (it defines: {1})", role,
                                                          _roles.Count == 0 ? "none" : string.Join(", ", SortedRoles())),
                                            "role");
            return MarkerIndex(name, "role");
        }

        // ---- high level (Eq. 5) ----

        /// <summary>The speech features stay at their input values (Eq. 5); styleOffset: shifted by the style's
        /// mean edit on them (Python's offset="style": the lip-sync kept, the mood's rest pose moved).</summary>
        public ConstraintSet AddKeepSpeech(bool styleOffset = false, double weight = 1.0, long frameBegin = 0,
                                           long frameEnd = Frames.End)
        {
            return AddKeep("KeepSpeech", 0, styleOffset, weight, frameBegin, frameEnd);
        }

        /// <summary>The expression features stay at their input values; styleOffset as AddKeepSpeech.</summary>
        public ConstraintSet AddKeepExpression(bool styleOffset = false, double weight = 1.0, long frameBegin = 0,
                                               long frameEnd = Frames.End)
        {
            return AddKeep("KeepExpression", 1, styleOffset, weight, frameBegin, frameEnd);
        }

        /// <summary>Only the named regions may change (RegionNames); the others keep their input features.</summary>
        public ConstraintSet AddRegions(string[] regions, double weight = 1.0, long frameBegin = 0,
                                        long frameEnd = Frames.End)
        {
            if (regions == null) throw new ArgumentNullException("regions");
            var allowed = new int[_regions.Length];
            foreach (var r in regions)
            {
                int i = Array.IndexOf(_regions, r);
                if (i < 0)
                    throw new ArgumentException(string.Format("unknown region '{0}'; the style has {1}", r,
                                                              string.Join(", ", _regions)), "regions");
                allowed[i] = 1;
            }
            var p = Params(weight, frameBegin, frameEnd);
            return Add("Regions", (ref Native.Error e) =>
                Native.cgp_constraints_add_regions(Live, allowed, (UIntPtr)(ulong)allowed.Length, ref p, ref e));
        }

        /// <summary>The edit acts on frames [start, end) only, eased in and out over `ease` frames.</summary>
        public ConstraintSet AddTimeline(long start, long end, long ease = 0)
        {
            return Add("Timeline", (ref Native.Error e) => Native.cgp_constraints_add_timeline(Live, start, end, ease, ref e));
        }

        // ---- mid level: distances (absolute `value` in marker units, or `scale` x the input frame's) ----

        /// <summary>Distance between markers a and b: value (absolute) or scale (relative to the input frame's
        /// distance); neither keeps the input's distance (scale 1).</summary>
        public ConstraintSet AddMarkerDistance(int a, int b, double? value = null, double? scale = null,
                                               double weight = 1.0, long frameBegin = 0, long frameEnd = Frames.End)
        {
            return AddDistance("MarkerDistance", a, b, value, scale, weight, frameBegin, frameEnd);
        }

        public ConstraintSet AddMarkerDistance(string a, string b, double? value = null, double? scale = null,
                                               double weight = 1.0, long frameBegin = 0, long frameEnd = Frames.End)
        {
            return AddDistance("MarkerDistance", MarkerIndex(a, "a"), MarkerIndex(b, "b"), value, scale, weight,
                               frameBegin, frameEnd);
        }

        /// <summary>mouth_corner_left to mouth_corner_right (the paper's example).</summary>
        public ConstraintSet AddMouthWidth(double? value = null, double? scale = null, double weight = 1.0,
                                           long frameBegin = 0, long frameEnd = Frames.End)
        {
            return AddDistance("MouthWidth", RoleIndex("mouth_corner_left"), RoleIndex("mouth_corner_right"), value,
                               scale, weight, frameBegin, frameEnd);
        }

        /// <summary>upper_lip_inner to lower_lip_inner (the mouth opening).</summary>
        public ConstraintSet AddMouthHeight(double? value = null, double? scale = null, double weight = 1.0,
                                            long frameBegin = 0, long frameEnd = Frames.End)
        {
            return AddDistance("MouthHeight", RoleIndex("upper_lip_inner"), RoleIndex("lower_lip_inner"), value,
                               scale, weight, frameBegin, frameEnd);
        }

        /// <summary>eye_upper_side to eye_lower_side.</summary>
        public ConstraintSet AddEyeOpenness(Side side, double? value = null, double? scale = null, double weight = 1.0,
                                            long frameBegin = 0, long frameEnd = Frames.End)
        {
            string s = SideName(side);
            return AddDistance("EyeOpenness", RoleIndex("eye_upper_" + s), RoleIndex("eye_lower_" + s), value, scale,
                               weight, frameBegin, frameEnd);
        }

        /// <summary>brow_side to eye_upper_side (brow to upper eyelid).</summary>
        public ConstraintSet AddBrowHeight(Side side, double? value = null, double? scale = null, double weight = 1.0,
                                           long frameBegin = 0, long frameEnd = Frames.End)
        {
            string s = SideName(side);
            return AddDistance("BrowHeight", RoleIndex("brow_" + s), RoleIndex("eye_upper_" + s), value, scale, weight,
                               frameBegin, frameEnd);
        }

        // ---- low level: marker positions ----

        /// <summary>Marker `marker` at target (x, y, z; the edited face's coordinates) on the frames given.</summary>
        public ConstraintSet AddMarkerPosition(int marker, double[] target, double weight = 1.0, long frameBegin = 0,
                                               long frameEnd = Frames.End)
        {
            CheckMarker(marker, "marker");
            if (target == null) throw new ArgumentNullException("target");
            if (target.Length != 3) throw new ArgumentException("target must hold x, y, z (3 values), not " + target.Length, "target");
            var t = (double[])target.Clone();
            var p = Params(weight, frameBegin, frameEnd);
            return Add("MarkerPosition", (ref Native.Error e) =>
                Native.cgp_constraints_add_marker_position(Live, (UIntPtr)(uint)marker, t, ref p, ref e));
        }

        public ConstraintSet AddMarkerPosition(string marker, double[] target, double weight = 1.0, long frameBegin = 0,
                                               long frameEnd = Frames.End)
        {
            return AddMarkerPosition(MarkerIndex(marker, "marker"), target, weight, frameBegin, frameEnd);
        }

        /// <summary>Marker `marker` along a trajectory: targets holds count x 3 values, for frames start ..
        /// start + count - 1.</summary>
        public ConstraintSet AddMarkerTrajectory(int marker, long start, double[] targets, double weight = 1.0)
        {
            CheckMarker(marker, "marker");
            if (targets == null) throw new ArgumentNullException("targets");
            if (targets.Length == 0 || targets.Length % 3 != 0)
                throw new ArgumentException("targets must hold count x 3 values (count >= 1), not " + targets.Length,
                                            "targets");
            var t = (double[])targets.Clone();
            var p = Params(weight, 0, Frames.End);
            return Add("MarkerTrajectory", (ref Native.Error e) =>
                Native.cgp_constraints_add_marker_trajectory(Live, (UIntPtr)(uint)marker, start,
                                                             (UIntPtr)(uint)(t.Length / 3), t, ref p, ref e));
        }

        public void Dispose()
        {
            _disposed = true;
            Handle.Dispose(); // editors that have the set hold the handle open (SafeHandle AddRef) until they drop it
        }

        // ---- internals ----

        internal ConstraintsHandle Live
        {
            get { if (_disposed || Handle.IsClosed) throw new ObjectDisposedException("ConstraintSet"); return Handle; }
        }

        private delegate int AddCall(ref Native.Error err);

        private ConstraintSet Add(string kind, AddCall call)
        {
            if (Users > 0)
                throw new InvalidOperationException("this ConstraintSet is set on an editor, which reads it while it "
                                                    + "edits: make another set, or SetConstraints(null) first");
            var err = Native.NewError();
            CgpException.Check(call(ref err), ref err);
            _kinds.Add(kind);
            return this;
        }

        private ConstraintSet AddKeep(string kind, int cKind, bool styleOffset, double weight, long frameBegin,
                                      long frameEnd)
        {
            var p = Params(weight, frameBegin, frameEnd);
            if (!styleOffset)
                return Add(kind, (ref Native.Error e) => cKind == 0
                    ? Native.cgp_constraints_add_keep_speech(Live, ref p, ref e)
                    : Native.cgp_constraints_add_keep_expression(Live, ref p, ref e));
            if (_meanEdit == null) throw _meanEditError;
            return Add(kind, (ref Native.Error e) =>
                Native.cgp_constraints_add_keep_offset(Live, cKind, _meanEdit, (UIntPtr)(ulong)_features, ref p, ref e));
        }

        // The mean edit of the style's GP (cgp_gp_mean_edit).
        private static double[] MeanEdit(StyleHandle style, int features)
        {
            var m = new double[features];
            var err = Native.NewError();
            CgpException.Check(Native.cgp_gp_mean_edit(Native.cgp_style_gp(style), m, (UIntPtr)(ulong)features,
                                                       ref err), ref err);
            return m;
        }

        private ConstraintSet AddDistance(string kind, int a, int b, double? value, double? scale, double weight,
                                          long frameBegin, long frameEnd)
        {
            CheckMarker(a, "a");
            CheckMarker(b, "b");
            if (a == b) throw new ArgumentException(string.Format("{0}: both ends are marker {1}", kind, a), "b");
            if (value.HasValue && scale.HasValue)
                throw new ArgumentException("give value (absolute) or scale (relative), not both", "scale");
            var p = Params(weight, frameBegin, frameEnd);
            int mode = value.HasValue ? 0 : 1; // CGP_DISTANCE_ABSOLUTE / RELATIVE
            double v = value.HasValue ? value.Value : (scale.HasValue ? scale.Value : 1.0);
            return Add(kind, (ref Native.Error e) =>
                Native.cgp_constraints_add_marker_distance(Live, (UIntPtr)(uint)a, (UIntPtr)(uint)b, v, mode, ref p,
                                                           ref e));
        }

        private Native.ConstraintParams Params(double weight, long frameBegin, long frameEnd)
        {
            var p = Native.cgp_constraint_params_default();
            p.weight = weight; // the library validates (finite, >= 0; the range non-empty, begin >= 0)
            p.frame_begin = frameBegin;
            p.frame_end = frameEnd;
            return p;
        }

        private void CheckMarker(int i, string name)
        {
            if (i < 0 || i >= _markerCount)
                throw new ArgumentOutOfRangeException(name, string.Format("{0} = {1} is not a marker index in [0, {2})",
                                                                          name, i, _markerCount));
        }

        private static string SideName(Side side)
        {
            if (side == Side.Left) return "left";
            if (side == Side.Right) return "right";
            throw new ArgumentOutOfRangeException("side");
        }

        private List<string> SortedRoles()
        {
            var l = new List<string>(_roles.Keys);
            l.Sort(StringComparer.Ordinal);
            return l;
        }

        // The style's layout JSON as Python saves it ({"layout": {"names", "roles", ...}, "region_names": [...]})
        // or a bare layout ({"names", "roles"}); anything missing leaves names / roles empty (index-based calls
        // still work) and regions numbered "0", "1", ...
        private static void ReadLayout(string json, int markers, int regions, out string[] names,
                                       out Dictionary<string, string> roles, out string[] regionNames)
        {
            names = new string[0];
            roles = new Dictionary<string, string>();
            regionNames = null;
            object root = json.Length == 0 ? null : MiniJson.Parse(json);
            var top = root as Dictionary<string, object>;
            if (top != null)
            {
                object o;
                var layout = top.TryGetValue("layout", out o) && o is Dictionary<string, object>
                    ? (Dictionary<string, object>)o : top;
                var n = layout.TryGetValue("names", out o) ? o as List<object> : null;
                if (n != null && n.Count == markers) names = n.ConvertAll(x => x as string ?? "").ToArray();
                var ro = layout.TryGetValue("roles", out o) ? o as Dictionary<string, object> : null;
                if (ro != null)
                    foreach (var kv in ro)
                        if (kv.Value is string) roles[kv.Key] = (string)kv.Value;
                var rn = top.TryGetValue("region_names", out o) ? o as List<object> : null;
                if (rn != null && rn.Count == regions) regionNames = rn.ConvertAll(x => x as string ?? "").ToArray();
            }
            if (regionNames == null)
            {
                regionNames = new string[regions];
                for (int i = 0; i < regions; i++) regionNames[i] = i.ToString(CultureInfo.InvariantCulture);
            }
        }
    }

    /// <summary>Frame-range constants of the constraint calls.</summary>
    public static class Frames
    {
        /// <summary>frameEnd meaning "to the end of the sequence" (CGP_FRAME_END).</summary>
        public const long End = long.MaxValue;
    }

    /// <summary>The solver's facts for one frame (cgp_solve_report); the arrays are indexed like the
    /// ConstraintSet (ConstraintSet.Kinds) and hold ConstraintCount entries.</summary>
    public sealed class SolveReport
    {
        public SolverMethod Method { get; private set; }
        public int Iterations { get; private set; }
        public int Rounds { get; private set; }
        public int ConstraintCount { get; private set; }
        public int FixedFeatures { get; private set; }
        public bool AllMet { get; private set; }
        public double Blend { get; private set; }
        public double Objective { get; private set; }
        public double[] Weight { get; private set; }
        public double[] Residual { get; private set; }
        public double[] Tolerance { get; private set; }
        public double[] Requested { get; private set; }
        public bool[] Active { get; private set; }
        public bool[] Exact { get; private set; }
        public bool[] Met { get; private set; }

        internal SolveReport(ref Native.SolveReport r)
        {
            int n = Math.Max(0, Math.Min(r.n_constraints, Native.MaxConstraints));
            Method = (SolverMethod)r.method;
            Iterations = r.iterations;
            Rounds = r.rounds;
            ConstraintCount = n;
            FixedFeatures = r.n_fixed;
            AllMet = r.all_met != 0;
            Blend = r.blend;
            Objective = r.objective;
            Weight = Head(r.weight, n);
            Residual = Head(r.residual, n);
            Tolerance = Head(r.tolerance, n);
            Requested = Head(r.requested, n);
            Active = Flags(r.active, n);
            Exact = Flags(r.exact, n);
            Met = Flags(r.met, n);
        }

        private static double[] Head(double[] a, int n) { var h = new double[n]; Array.Copy(a, h, n); return h; }
        private static bool[] Flags(int[] a, int n) { var h = new bool[n]; for (int i = 0; i < n; i++) h[i] = a[i] != 0; return h; }
    }

    /// <summary>The weights path's facts for one frame (cgp_rig_report).</summary>
    public sealed class RigReport
    {
        /// <summary>RMS marker residual of the weight solve, in the markers' units.</summary>
        public double Residual { get; private set; }
        public int Iterations { get; private set; }
        public int Free { get; private set; }
        public int AtLower { get; private set; }
        public int AtUpper { get; private set; }

        internal RigReport(ref Native.RigReport r)
        {
            Residual = r.residual;
            Iterations = r.iterations;
            Free = r.n_free;
            AtLower = r.n_lower;
            AtUpper = r.n_upper;
        }
    }

    /// <summary>One frame's facts (cgp_editor_report): the confidence, the guard, the GP variance, the
    /// novelty, the solver's report and, on the weights path, the rig's.</summary>
    public sealed class FrameReport
    {
        /// <summary>c = clip(1 - V / theta2, 0, 1).</summary>
        public double Confidence { get; private set; }
        /// <summary>g(c~) the guard applied (1 with the guard off).</summary>
        public double GuardFactor { get; private set; }
        /// <summary>The GP's latent variance V(x) (Eq. 3).</summary>
        public double Variance { get; private set; }
        /// <summary>c_n, 1 on frames like the style's source performance (1 with the guard off).</summary>
        public double Novelty { get; private set; }
        public SolveReport Solve { get; private set; }
        /// <summary>The weight solve's report (weights path only; else null).</summary>
        public RigReport Rig { get; private set; }

        internal FrameReport(ref Native.EditorReport r, RigReport rig)
        {
            Confidence = r.confidence;
            GuardFactor = r.guard_factor;
            Variance = r.variance;
            Novelty = r.novelty;
            Solve = new SolveReport(ref r.solve);
            Rig = rig;
        }

        internal static readonly int NativeSize = Marshal.SizeOf(typeof(Native.EditorReport));
        internal static readonly int RigNativeSize = Marshal.SizeOf(typeof(Native.RigReport));

        // `frames` reports from native buffers (rig: IntPtr.Zero off the weights path).
        internal static FrameReport[] Read(IntPtr reports, IntPtr rig, int frames)
        {
            var a = new FrameReport[frames];
            for (int f = 0; f < frames; f++)
            {
                var r = (Native.EditorReport)Marshal.PtrToStructure(new IntPtr(reports.ToInt64() + (long)f * NativeSize),
                                                                    typeof(Native.EditorReport));
                RigReport rr = null;
                if (rig != IntPtr.Zero)
                {
                    var g = (Native.RigReport)Marshal.PtrToStructure(new IntPtr(rig.ToInt64() + (long)f * RigNativeSize),
                                                                     typeof(Native.RigReport));
                    rr = new RigReport(ref g);
                }
                a[f] = new FrameReport(ref r, rr);
            }
            return a;
        }
    }

    /// <summary>Options of one EditSequence / EditSequenceWeights call.</summary>
    public sealed class SequenceOptions
    {
        /// <summary>Return a FrameReport per frame (costs a copy per frame; off by default).</summary>
        public bool Reports;
        /// <summary>Told the share of frames done between blocks of 256 frames, on the calling thread.</summary>
        public IProgress<double> Progress;
        /// <summary>Checked between blocks of 256 frames: a cancelled token stops the call, which throws
        /// OperationCanceledException (the outputs are then unspecified).</summary>
        public CancellationToken Cancellation;
        /// <summary>Threads (0: the editor's EditorOptions.Threads); results do not depend on it.</summary>
        public int Threads;
    }

    // A minimal JSON reader for the style's layout JSON (objects, arrays, strings, numbers, true/false/null):
    // bounded by the text's length, throws FormatException on malformed text. Not a general-purpose parser.
    internal sealed class MiniJson
    {
        private readonly string _s;
        private int _i;
        private int _depth;
        private MiniJson(string s) { _s = s; }

        internal static object Parse(string s)
        {
            var p = new MiniJson(s);
            object v = p.Value();
            p.Space();
            if (p._i != s.Length) throw new FormatException("layout JSON: text after the value at " + p._i);
            return v;
        }

        private void Space() { while (_i < _s.Length && char.IsWhiteSpace(_s[_i])) _i++; }

        private char Peek()
        {
            Space();
            if (_i >= _s.Length) throw new FormatException("layout JSON: unexpected end");
            return _s[_i];
        }

        private object Value()
        {
            if (++_depth > 64) throw new FormatException("layout JSON: nested deeper than 64");
            try
            {
                char c = Peek();
                if (c == '{') return Obj();
                if (c == '[') return Arr();
                if (c == '"') return Str();
                if (Lit("true")) return true;
                if (Lit("false")) return false;
                if (Lit("null")) return null;
                return Num();
            }
            finally { _depth--; }
        }

        private bool Lit(string w)
        {
            if (string.CompareOrdinal(_s, _i, w, 0, w.Length) != 0) return false;
            _i += w.Length;
            return true;
        }

        private Dictionary<string, object> Obj()
        {
            var d = new Dictionary<string, object>();
            _i++;
            if (Peek() == '}') { _i++; return d; }
            while (true)
            {
                if (Peek() != '"') throw new FormatException("layout JSON: expected a key at " + _i);
                string k = Str();
                if (Peek() != ':') throw new FormatException("layout JSON: expected ':' at " + _i);
                _i++;
                d[k] = Value();
                char c = Peek();
                _i++;
                if (c == '}') return d;
                if (c != ',') throw new FormatException("layout JSON: expected ',' or '}' at " + (_i - 1));
            }
        }

        private List<object> Arr()
        {
            var l = new List<object>();
            _i++;
            if (Peek() == ']') { _i++; return l; }
            while (true)
            {
                l.Add(Value());
                char c = Peek();
                _i++;
                if (c == ']') return l;
                if (c != ',') throw new FormatException("layout JSON: expected ',' or ']' at " + (_i - 1));
            }
        }

        private string Str()
        {
            var b = new StringBuilder();
            _i++; // the opening quote
            while (true)
            {
                if (_i >= _s.Length) throw new FormatException("layout JSON: unterminated string");
                char c = _s[_i++];
                if (c == '"') return b.ToString();
                if (c != '\\') { b.Append(c); continue; }
                if (_i >= _s.Length) throw new FormatException("layout JSON: unterminated escape");
                char e = _s[_i++];
                switch (e)
                {
                    case 'n': b.Append('\n'); break;
                    case 't': b.Append('\t'); break;
                    case 'r': b.Append('\r'); break;
                    case 'b': b.Append('\b'); break;
                    case 'f': b.Append('\f'); break;
                    case 'u':
                        if (_i + 4 > _s.Length) throw new FormatException("layout JSON: short \\u escape");
                        b.Append((char)int.Parse(_s.Substring(_i, 4), NumberStyles.HexNumber, CultureInfo.InvariantCulture));
                        _i += 4;
                        break;
                    default: b.Append(e); break; // \" \\ \/
                }
            }
        }

        private double Num()
        {
            int start = _i;
            while (_i < _s.Length && "+-0123456789.eE".IndexOf(_s[_i]) >= 0) _i++;
            double v;
            if (_i == start || !double.TryParse(_s.Substring(start, _i - start), NumberStyles.Float,
                                                CultureInfo.InvariantCulture, out v))
                throw new FormatException("layout JSON: unexpected text at " + start);
            return v;
        }
    }
}
