// The C# binding's test driver, run by tests/python/test_csharp.py (`make test-csharp`):
//   CgpTest.exe abi <abi_probe output>            struct sizes / offsets agree with the C compiler's
//   CgpTest.exe apply <style> <markers.bin> <face.cgpf|-> <out.bin> [f32]
//                                                   the style applied to a sequence, written for Python to compare
//   CgpTest.exe bad <style> <newer> <damaged> <face.cgpf>  bad input raises the right exception
//   CgpTest.exe weights <style> <rig.bin> <weights.bin> <out.bin> [reports.bin]
//                                                   the weights path (a rig's weights in and out), and its bad input
//   CgpTest.exe constrained <style> <markers.bin> <face.cgpf|-> <constraints.txt> <out.bin> <reports.bin>
//                                                   a ConstraintSet (one constraint a line, engine_bindings.py's
//                                                   text form) applied with per-frame reports
//   CgpTest.exe cancel <style> <markers.bin>        progress and cancellation of EditSequence
//   CgpTest.exe badconstraints <style>              bad constraint input raises the right exception
// The binary formats are examples/embed's (CGPM markers, CGPO output), read by test_embed.py's helpers; face
// files are saved from Python (cgp.Face).
using System;
using System.Collections.Generic;
using System.IO;
using System.Runtime.InteropServices;
using System.Threading;
using Cgp;

internal static class CgpTest
{
    private static int Main(string[] args)
    {
        try
        {
            if (args.Length == 2 && args[0] == "abi") return Abi(args[1]);
            if ((args.Length == 5 || args.Length == 6) && args[0] == "apply")
                return Apply(args[1], args[2], args[3], args[4], args.Length == 6 && args[5] == "f32");
            if (args.Length == 5 && args[0] == "bad") return Bad(args[1], args[2], args[3], args[4]);
            if ((args.Length == 5 || args.Length == 6) && args[0] == "weights")
                return Weights(args[1], args[2], args[3], args[4], args.Length == 6 ? args[5] : null);
            if (args.Length == 5 && args[0] == "weightspace")
                return WeightSpaces(args[1], args[2], args[3], args[4]);
            if (args.Length == 7 && args[0] == "constrained")
                return Constrained(args[1], args[2], args[3], args[4], args[5], args[6]);
            if (args.Length == 3 && args[0] == "cancel") return Cancel(args[1], args[2]);
            if (args.Length == 2 && args[0] == "badconstraints") return BadConstraints(args[1]);
        }
        catch (Exception e)
        {
            Console.Error.WriteLine("CgpTest: " + e);
            return 1;
        }
        Console.Error.WriteLine("usage: CgpTest.exe abi|apply|bad ...");
        return 2;
    }

    // ---- weightspace: Editor.SetWeightSpace in every space, against Python's StyleModel.apply(space=...) ----
    // Writes outPrefix.<space>.bin (CGPV: F, K, M | weights F x K) for style, markers, weights and both.
    private static int WeightSpaces(string stylePath, string rigPath, string weightsPath, string outPrefix)
    {
        int K, M, F;
        double[] neutral, deltas, lower, upper, w;
        using (var r = new BinaryReader(File.OpenRead(rigPath)))
        {
            if (new string(r.ReadChars(4)) != "CGPG") throw new Exception(rigPath + ": not a CGPG file");
            K = (int)r.ReadUInt32(); M = (int)r.ReadUInt32(); r.ReadUInt32();
            neutral = ReadDoubles(r, M * 3); deltas = ReadDoubles(r, K * M * 3);
            lower = ReadDoubles(r, K); upper = ReadDoubles(r, K);
        }
        using (var r = new BinaryReader(File.OpenRead(weightsPath)))
        {
            if (new string(r.ReadChars(4)) != "CGPW") throw new Exception(weightsPath + ": not a CGPW file");
            F = (int)r.ReadUInt32(); if ((int)r.ReadUInt32() != K) throw new Exception("weights: not K shapes");
            r.ReadUInt32();
            w = ReadDoubles(r, F * K);
        }
        using (var style = Style.Load(stylePath))
        using (var rig = new Rig(K, deltas, neutral, lower, upper))
        using (var editor = new Editor(style))
        {
            Expect<ArgumentOutOfRangeException>("space 7", () => editor.SetWeightSpace((WeightSpace)7),
                                                e => e.ParamName == "space");
            editor.SetRig(rig);
            foreach (var space in new[] { WeightSpace.Style, WeightSpace.Markers, WeightSpace.Weights, WeightSpace.Both })
            {
                editor.SetWeightSpace(space);
                var wOut = new double[F * K];
                editor.EditSequenceWeights(0, F, w, wOut, null, null);
                var one = new double[K];
                var oneOut = new double[K];
                // a frame call starts cold and reaches the KKT point the sequence's warm starts reach: frame 0
                // (the chunk's cold start) bit for bit, the others within the solver's KKT tolerance
                for (int f = 0; f < F; f++)
                {
                    Array.Copy(w, f * K, one, 0, K);
                    editor.EditFrameWeights(f, one, oneOut);
                    for (int k = 0; k < K; k++)
                        if (f == 0 ? oneOut[k] != wOut[k] : Math.Abs(oneOut[k] - wOut[f * K + k]) > 1e-8)
                            throw new Exception(string.Format("{0}: frame {1} differs from the sequence", space, f));
                }
                using (var o = new BinaryWriter(File.Create(outPrefix + "." + space.ToString().ToLowerInvariant() + ".bin")))
                {
                    o.Write(System.Text.Encoding.ASCII.GetBytes("CGPV"));
                    o.Write((uint)F); o.Write((uint)K); o.Write((uint)M);
                    foreach (var v in wOut) o.Write(v);
                }
            }
        }
        // a rig of K - 1 shapes: refused by SetRig in the weights space, and the weights space refused with it set
        var shortDeltas = new double[(K - 1) * M * 3];
        Array.Copy(deltas, shortDeltas, shortDeltas.Length);
        using (var style = Style.Load(stylePath))
        using (var shortRig = new Rig(K - 1, shortDeltas, neutral))
        using (var editor = new Editor(style))
        {
            editor.SetWeightSpace(WeightSpace.Weights);
            Expect<CgpException>("rig of K - 1 shapes in the weights space", () => editor.SetRig(shortRig),
                                 Status(CgpStatus.InvalidArg, "shapes"));
            editor.SetWeightSpace(WeightSpace.Markers);
            editor.SetRig(shortRig);
            Expect<CgpException>("weights space with a rig of K - 1 shapes",
                                 () => editor.SetWeightSpace(WeightSpace.Both), Status(CgpStatus.InvalidArg, "shapes"));
        }
        Console.WriteLine("weight spaces applied to {0} frames", F);
        return _failures == 0 ? 0 : 1;
    }

    // ---- abi ----
    private static int Abi(string probePath)
    {
        var c = new Dictionary<string, long>();
        foreach (var line in File.ReadAllLines(probePath))
        {
            var parts = line.Split(' ');
            c[parts[0]] = long.Parse(parts[1]);
        }
        var cs = new Dictionary<string, long>
        {
            { "cgp_error", Marshal.SizeOf(typeof(Native.Error)) },
            { "cgp_error.msg", (long)Marshal.OffsetOf(typeof(Native.Error), "msg") },
            { "cgp_solver_opts", Marshal.SizeOf(typeof(Native.SolverOpts)) },
            { "cgp_editor_opts", Marshal.SizeOf(typeof(Native.EditorOpts)) },
            { "cgp_rig_solve_opts", Marshal.SizeOf(typeof(Native.RigSolveOpts)) },
        };
        foreach (var f in new[] { "smooth", "sparsity", "max_iterations" })
            cs["cgp_rig_solve_opts." + f] = (long)Marshal.OffsetOf(typeof(Native.RigSolveOpts), f);
        foreach (var f in new[] { "penalty", "max_rounds", "length_scale", "exact_fixing", "precondition", "allocator",
                                  "parallel_for" })
            cs["cgp_solver_opts." + f] = (long)Marshal.OffsetOf(typeof(Native.SolverOpts), f);
        foreach (var f in new[] { "use_guard", "solver", "stretch", "bend", "deformer_mode", "vertex_type", "threads",
                                  "allocator", "parallel_for" })
            cs["cgp_editor_opts." + f] = (long)Marshal.OffsetOf(typeof(Native.EditorOpts), f);
        cs["cgp_constraint_params"] = Marshal.SizeOf(typeof(Native.ConstraintParams));
        foreach (var f in new[] { "weight", "frame_begin", "frame_end", "tolerance", "scale" })
            cs["cgp_constraint_params." + f] = (long)Marshal.OffsetOf(typeof(Native.ConstraintParams), f);
        cs["cgp_solve_report"] = Marshal.SizeOf(typeof(Native.SolveReport));
        foreach (var f in new[] { "all_met", "blend", "objective", "weight", "residual", "active", "met", "requested" })
            cs["cgp_solve_report." + f] = (long)Marshal.OffsetOf(typeof(Native.SolveReport), f);
        cs["cgp_editor_report"] = Marshal.SizeOf(typeof(Native.EditorReport));
        foreach (var f in new[] { "variance", "solve", "novelty" })
            cs["cgp_editor_report." + f] = (long)Marshal.OffsetOf(typeof(Native.EditorReport), f);
        cs["cgp_rig_report"] = Marshal.SizeOf(typeof(Native.RigReport));
        foreach (var f in new[] { "iterations", "n_upper" })
            cs["cgp_rig_report." + f] = (long)Marshal.OffsetOf(typeof(Native.RigReport), f);
        int bad = 0;
        foreach (var kv in c)
        {
            long mine;
            if (!cs.TryGetValue(kv.Key, out mine)) { Console.WriteLine("FAIL {0}: not mirrored in C#", kv.Key); bad++; }
            else if (mine != kv.Value) { Console.WriteLine("FAIL {0}: C {1}, C# {2}", kv.Key, kv.Value, mine); bad++; }
            else Console.WriteLine("ok {0} {1}", kv.Key, mine);
        }
        // The defaults round-trip through the by-value return: a misplaced field would show here.
        var o = Native.cgp_editor_opts_default();
        if (o.guard != Native.OptsGuard || o.solver.guard != Native.OptsGuard || o.use_guard != -1 || o.stretch != 1.0 ||
            o.bend != 1.0 || o.solver.penalty != 50.0 || o.solver.max_rounds != 8 || o.threads != 0 ||
            o.vertex_type != 0 || o.allocator != IntPtr.Zero)
        {
            Console.WriteLine("FAIL cgp_editor_opts_default: fields not where C put them"); bad++;
        }
        else Console.WriteLine("ok cgp_editor_opts_default");
        return bad == 0 ? 0 : 1;
    }

    // ---- apply ----
    private static int Apply(string stylePath, string markersPath, string facePath, string outPath, bool f32)
    {
        int frames, m;
        double[] neutral, markers;
        ReadMarkers(markersPath, out frames, out m, out neutral, out markers);

        using (var fromFile = Style.Load(stylePath))
        using (var style = Style.FromBytes(File.ReadAllBytes(stylePath)))
        using (var face = facePath == "-" ? null : Face.FromBytes(File.ReadAllBytes(facePath)))
        using (var faceFromFile = facePath == "-" ? null : Face.Load(facePath))
        {
            Console.WriteLine("libcgp_runtime {0}; style: M = {1}, fps = {2}, guard {3}", Library.Version,
                              style.MarkerCount, style.Fps, style.GuardEnabled);
            if (style.MarkerCount != m) throw new Exception("marker count of the sequence differs from the style's");
            int n = face == null ? 0 : face.VertexCount;
            var opts = new EditorOptions { VertexType = f32 ? VertexType.Float32 : VertexType.Float64 };
            using (var editor = new Editor(style, face, neutral, opts))
            using (var editor2 = new Editor(fromFile, faceFromFile, neutral, opts))
            {
                if (editor.VertexCount != n) throw new Exception("the editor's vertex count differs from the face's");
                var outMarkers = new double[markers.Length];
                var conf = new double[frames];
                Array verts = n == 0 ? null : (f32 ? (Array)new float[(long)frames * n * 3] : new double[(long)frames * n * 3]);
                editor.EditSequence(0, frames, markers, outMarkers, conf, verts);

                // Frame by frame on the editor from the files: bit-identical to the sequence (cgp.h's promise).
                var one = new double[m * 3];
                var oneOut = new double[m * 3];
                Array oneVerts = n == 0 ? null : (f32 ? (Array)new float[n * 3] : new double[n * 3]);
                for (int f = 0; f < frames; f++)
                {
                    Array.Copy(markers, (long)f * m * 3, one, 0, m * 3);
                    double c = editor2.EditFrame(f, one, oneOut, oneVerts);
                    for (int i = 0; i < m * 3; i++)
                        if (oneOut[i] != outMarkers[(long)f * m * 3 + i])
                            throw new Exception(string.Format("frame {0}: EditFrame differs from EditSequence", f));
                    if (c != conf[f]) throw new Exception(string.Format("frame {0}: confidence differs", f));
                    if (oneVerts != null)
                        for (int i = 0; i < n * 3; i++)
                            if (!oneVerts.GetValue(i).Equals(verts.GetValue((long)f * n * 3 + i)))
                                throw new Exception(string.Format("frame {0}: EditFrame's mesh differs", f));
                }
                WriteOutput(outPath, frames, m, n, outMarkers, conf, verts);
            }
        }
        Console.WriteLine("applied to {0} frames", frames);
        return 0;
    }

    // ---- bad input ----
    private static int _failures;

    private static void Expect<T>(string name, Action action, Func<T, bool> check) where T : Exception
    {
        try
        {
            action();
            Console.WriteLine("FAIL {0}: no exception", name); _failures++;
        }
        catch (T e)
        {
            if (check(e)) Console.WriteLine("ok {0}: {1}: {2}", name, e.GetType().Name, e.Message.Replace('\n', ' '));
            else { Console.WriteLine("FAIL {0}: {1}: {2}", name, e.GetType().Name, e.Message); _failures++; }
        }
        catch (Exception e)
        {
            Console.WriteLine("FAIL {0}: unexpected {1}: {2}", name, e.GetType().Name, e.Message); _failures++;
        }
    }

    private static Func<CgpException, bool> Status(CgpStatus s, string inMessage = null)
    {
        return e => e.Status == s && e.Message.Length > 0 && (inMessage == null || e.Message.Contains(inMessage));
    }

    private static Func<ArgumentException, bool> Param(string p)
    {
        return e => e.ParamName == p;
    }

    private static int Bad(string stylePath, string newerPath, string damagedPath, string facePath)
    {
        string missing = Path.Combine(Path.GetTempPath(), "cgp-no-such-dir", "missing.cgps");
        Expect<CgpException>("missing file", () => Style.Load(missing), Status(CgpStatus.IO, "missing.cgps"));
        Expect<CgpException>("newer file", () => Style.Load(newerPath), Status(CgpStatus.UnsupportedVersion));
        Expect<CgpException>("damaged file", () => Style.Load(damagedPath), Status(CgpStatus.BadFormat));
        byte[] good = File.ReadAllBytes(stylePath);
        var truncated = new byte[good.Length / 2];
        Array.Copy(good, truncated, truncated.Length);
        Expect<CgpException>("truncated bytes", () => Style.FromBytes(truncated), Status(CgpStatus.BadFormat));
        Expect<CgpException>("empty bytes", () => Style.FromBytes(new byte[0]), e => e.Status < 0);
        Expect<ArgumentNullException>("null path", () => Style.Load(null), Param("path"));
        Expect<ArgumentNullException>("null bytes", () => Style.FromBytes(null), Param("data"));

        using (var style = Style.FromBytes(good))
        {
            int m = style.MarkerCount;
            Expect<ArgumentNullException>("null style", () => new Editor(null), Param("style"));
            Expect<ArgumentException>("short target neutral", () => new Editor(style, new double[m * 3 - 1]),
                                      Param("targetNeutral"));
            var nanNeutral = style.SourceNeutral;
            nanNeutral[5] = double.NaN;
            Expect<CgpException>("NaN target neutral", () => new Editor(style, nanNeutral), Status(CgpStatus.NonFinite));
            Expect<ArgumentOutOfRangeException>("negative threads",
                                                () => new Editor(style, null, new EditorOptions { Threads = -1 }),
                                                Param("Threads"));
            // Face files: damaged, truncated, null; a face editor's vertex buffers checked by type and length.
            byte[] faceBytes = File.ReadAllBytes(facePath);
            var flipped = (byte[])faceBytes.Clone();
            flipped[flipped.Length / 2] ^= 0x40;
            Expect<CgpException>("damaged face", () => Face.FromBytes(flipped), Status(CgpStatus.BadFormat));
            var cut = new byte[faceBytes.Length - 9];
            Array.Copy(faceBytes, cut, cut.Length);
            Expect<CgpException>("truncated face", () => Face.FromBytes(cut), Status(CgpStatus.BadFormat));
            Expect<CgpException>("style file as a face", () => Face.FromBytes(good), e => e.Status == CgpStatus.BadFormat);
            Expect<ArgumentNullException>("null face path", () => Face.Load(null), Param("path"));
            using (var face = Face.FromBytes(faceBytes))
            using (var meshEditor = new Editor(style, face, null))
            {
                var x0 = style.SourceNeutral;
                var y0 = new double[m * 3];
                Expect<ArgumentException>("short vertices", () => meshEditor.EditFrame(0, x0, y0, new double[3]),
                                          Param("verticesOut"));
                Expect<ArgumentException>("float vertices for a float64 editor",
                                          () => meshEditor.EditFrame(0, x0, y0, new float[face.VertexCount * 3]),
                                          Param("verticesOut"));
                face.Dispose(); // the editor keeps it alive
                meshEditor.EditFrame(0, x0, y0, new double[meshEditor.VertexCount * 3]);
                Console.WriteLine("ok face editor after its face's Dispose");
                Expect<ObjectDisposedException>("disposed face", () => { var unused = face.VertexCount; }, e => true);
            }

            var editor = new Editor(style, style.SourceNeutral);
            var x = style.SourceNeutral;
            var y = new double[m * 3];
            Expect<ArgumentException>("short markers", () => editor.EditFrame(0, new double[m * 3 - 3], y),
                                      Param("markersIn"));
            Expect<ArgumentNullException>("null output", () => editor.EditFrame(0, x, null), Param("markersOut"));
            Expect<ArgumentException>("vertices without a mesh", () => editor.EditFrame(0, x, y, new double[9]),
                                      Param("verticesOut"));
            var nan = (double[])x.Clone();
            nan[7] = double.PositiveInfinity;
            Expect<CgpException>("Inf marker", () => editor.EditFrame(0, nan, y), Status(CgpStatus.NonFinite));
            var seq = new double[2 * m * 3];
            Array.Copy(x, 0, seq, 0, m * 3);
            Array.Copy(nan, 0, seq, m * 3, m * 3);
            Expect<CgpException>("Inf marker in frame 1 of a sequence",
                                 () => editor.EditSequence(0, 2, seq, new double[seq.Length]),
                                 Status(CgpStatus.NonFinite, string.Format("[{0}]", m * 3 + 7)));
            Expect<CgpException>("negative first frame",
                                 () => editor.EditSequence(-1, 1, x, y), Status(CgpStatus.InvalidArg));
            Expect<ArgumentException>("short confidence",
                                      () => editor.EditSequence(0, 1, x, y, new double[2]), Param("confidenceOut"));

            // The editor keeps its style alive: disposing the style first is safe.
            style.Dispose();
            Expect<ObjectDisposedException>("disposed style", () => { var unused = style.MarkerCount; }, e => true);
            double c = editor.EditFrame(0, x, y);
            if (!(c >= 0 && c <= 1)) { Console.WriteLine("FAIL editor after its style's Dispose: confidence " + c); _failures++; }
            else Console.WriteLine("ok editor after its style's Dispose");
            editor.Dispose();
            editor.Dispose(); // twice is fine
            Expect<ObjectDisposedException>("disposed editor", () => editor.EditFrame(0, x, y), e => true);
        }
        Console.WriteLine(_failures == 0 ? "all bad-input checks passed" : _failures + " bad-input checks failed");
        return _failures == 0 ? 0 : 1;
    }

    // ---- the weights path ----
    // rig.bin: "CGPG" | u32 K, M, 0 | neutral M x 3 | deltas K x M x 3 | lower K | upper K (float64)
    // weights.bin: "CGPW" | u32 F, K, 0 | F x K;  out.bin: "CGPV" | u32 F, K, M | weights F x K | markers F x M x 3 | confidence F
    private static int Weights(string stylePath, string rigPath, string weightsPath, string outPath, string reportsPath)
    {
        int K, M, F, K2;
        double[] neutral, deltas, lower, upper, w;
        using (var r = new BinaryReader(File.OpenRead(rigPath)))
        {
            if (new string(r.ReadChars(4)) != "CGPG") throw new Exception(rigPath + ": not a CGPG file");
            K = (int)r.ReadUInt32(); M = (int)r.ReadUInt32(); r.ReadUInt32();
            neutral = ReadDoubles(r, M * 3); deltas = ReadDoubles(r, K * M * 3);
            lower = ReadDoubles(r, K); upper = ReadDoubles(r, K);
        }
        using (var r = new BinaryReader(File.OpenRead(weightsPath)))
        {
            if (new string(r.ReadChars(4)) != "CGPW") throw new Exception(weightsPath + ": not a CGPW file");
            F = (int)r.ReadUInt32(); K2 = (int)r.ReadUInt32(); r.ReadUInt32();
            w = ReadDoubles(r, F * K2);
        }
        if (K2 != K) throw new Exception("the weights' shape count differs from the rig's");
        using (var style = Style.Load(stylePath))
        using (var rig = new Rig(K, deltas, neutral, lower, upper))
        using (var editor = new Editor(style, neutral))
        {
            Expect<InvalidOperationException>("weights before SetRig",
                                              () => editor.EditFrameWeights(0, new double[K], new double[K]), e => true);
            var shortNeutral = new double[(M - 1) * 3];
            Array.Copy(neutral, shortNeutral, shortNeutral.Length);
            var shortDeltas = new double[K * (M - 1) * 3]; // each shape without its last marker
            for (int k = 0; k < K; k++) Array.Copy(deltas, k * M * 3, shortDeltas, k * (M - 1) * 3, (M - 1) * 3);
            using (var other = new Rig(K, shortDeltas, shortNeutral))
                Expect<ArgumentException>("rig of another marker count", () => editor.SetRig(other), Param("rig"));
            Expect<ArgumentException>("rig with short deltas", () => new Rig(K, new double[3], neutral), Param("deltas"));
            var badBounds = new double[K];
            for (int k = 0; k < K; k++) badBounds[k] = -1;
            Expect<CgpException>("rig with upper < lower", () => new Rig(K, deltas, neutral, null, badBounds),
                                 Status(CgpStatus.InvalidArg));
            editor.SetRig(rig);
            rig.Dispose(); // the editor keeps it alive
            var nanW = new double[K];
            nanW[1] = double.NaN;
            Expect<CgpException>("NaN weight", () => editor.EditFrameWeights(0, nanW, new double[K]),
                                 Status(CgpStatus.NonFinite, "weights_in[1] is NaN (shape 1)"));
            Expect<ArgumentException>("short weights", () => editor.EditFrameWeights(0, new double[K - 1], new double[K]),
                                      Param("weightsIn"));

            var wOut = new double[F * K];
            var mOut = new double[F * M * 3];
            var conf = new double[F];
            editor.EditSequenceWeights(0, F, w, wOut, mOut, conf);
            // With reports (the rig's residual per frame): the same numbers, and the reports of EditFrameWeights
            var wOut2 = new double[F * K];
            var reports = editor.EditSequenceWeights(0, F, w, wOut2, null, null, null,
                                                     new SequenceOptions { Reports = true });
            for (int i = 0; i < wOut.Length; i++)
                if (wOut2[i] != wOut[i]) throw new Exception("EditSequenceWeights with reports differs");
            if (reports.Length != F || reports[0].Rig == null) throw new Exception("no rig reports");
            {
                FrameReport rep0;
                var oneOut0 = new double[K];
                var w0 = new double[K];
                Array.Copy(w, w0, K);
                double c0 = editor.EditFrameWeights(0, w0, oneOut0, null, null, out rep0);
                if (c0 != conf[0] || rep0.Rig.Residual != reports[0].Rig.Residual || rep0.Confidence != c0)
                    throw new Exception("EditFrameWeights' report differs from the sequence's");
                Console.WriteLine("ok weights reports: rig residual {0:R}", rep0.Rig.Residual);
            }
            if (reportsPath != null) WriteReports(reportsPath, reports);
            var one = new double[K];
            var oneOut = new double[K];
            for (int f = 0; f < F; f++)
            {
                Array.Copy(w, f * K, one, 0, K);
                double c = editor.EditFrameWeights(f, one, oneOut);
                for (int k = 0; k < K; k++)
                    if (oneOut[k] != wOut[f * K + k])
                        throw new Exception(string.Format("frame {0}: EditFrameWeights differs from EditSequenceWeights", f));
                if (c != conf[f]) throw new Exception(string.Format("frame {0}: confidence differs", f));
            }
            using (var o = new BinaryWriter(File.Create(outPath)))
            {
                o.Write(new[] { 'C', 'G', 'P', 'V' });
                o.Write((uint)F); o.Write((uint)K); o.Write((uint)M);
                foreach (var v in wOut) o.Write(v);
                foreach (var v in mOut) o.Write(v);
                foreach (var v in conf) o.Write(v);
            }
        }
        Console.WriteLine("weights path applied to {0} frames", F);
        return _failures == 0 ? 0 : 1;
    }

    // ---- constraints, reports ----
    // One constraint a line: `Type key=value ...` (engine_bindings.write_constraints_text).
    private static ConstraintSet ReadConstraints(Style style, string path)
    {
        var set = new ConstraintSet(style);
        foreach (var raw in File.ReadAllLines(path))
        {
            var line = raw.Trim();
            if (line.Length == 0) continue;
            var words = line.Split(' ');
            var kv = new Dictionary<string, string>();
            for (int i = 1; i < words.Length; i++)
            {
                int eq = words[i].IndexOf('=');
                kv[words[i].Substring(0, eq)] = words[i].Substring(eq + 1);
            }
            Func<string, double?> num = k => kv.ContainsKey(k) ? (double?)D(kv[k]) : null;
            double weight = num("weight") ?? 1.0;
            long begin = 0, end = Frames.End;
            if (kv.ContainsKey("frames"))
            {
                var r = kv["frames"].Split(':');
                begin = long.Parse(r[0]);
                end = long.Parse(r[1]);
            }
            Side side = kv.ContainsKey("side") && kv["side"] == "right" ? Side.Right : Side.Left;
            switch (words[0])
            {
                case "MouthWidth": set.AddMouthWidth(num("value"), num("scale"), weight, begin, end); break;
                case "MouthHeight": set.AddMouthHeight(num("value"), num("scale"), weight, begin, end); break;
                case "EyeOpenness": set.AddEyeOpenness(side, num("value"), num("scale"), weight, begin, end); break;
                case "BrowHeight": set.AddBrowHeight(side, num("value"), num("scale"), weight, begin, end); break;
                case "MarkerDistance":
                    set.AddMarkerDistance(kv["a"], kv["b"], num("value"), num("scale"), weight, begin, end); break;
                case "KeepSpeech":
                    set.AddKeepSpeech(kv.ContainsKey("offset") && kv["offset"] == "style", weight, begin, end); break;
                case "KeepExpression":
                    set.AddKeepExpression(kv.ContainsKey("offset") && kv["offset"] == "style", weight, begin, end); break;
                case "Regions": set.AddRegions(kv["regions"].Split(','), weight, begin, end); break;
                case "Timeline":
                    set.AddTimeline(long.Parse(kv["start"]), long.Parse(kv["end"]),
                                    kv.ContainsKey("ease") ? long.Parse(kv["ease"]) : 0);
                    break;
                case "MarkerPosition":
                {
                    var rows = kv["target"].Split(';');
                    var t = new List<double>();
                    foreach (var row in rows) foreach (var v in row.Split(',')) t.Add(D(v));
                    if (rows.Length == 1) set.AddMarkerPosition(kv["marker"], t.ToArray(), weight, begin, end);
                    else set.AddMarkerTrajectory(set.MarkerIndex(kv["marker"]), begin, t.ToArray(), weight);
                    break;
                }
                default: throw new Exception("unknown constraint type " + words[0]);
            }
        }
        return set;
    }

    private static double D(string s) { return double.Parse(s, System.Globalization.CultureInfo.InvariantCulture); }

    private static int Constrained(string stylePath, string markersPath, string facePath, string constraintsPath,
                                   string outPath, string reportsPath)
    {
        int frames, m;
        double[] neutral, markers;
        ReadMarkers(markersPath, out frames, out m, out neutral, out markers);
        using (var style = Style.Load(stylePath))
        using (var face = facePath == "-" ? null : Face.Load(facePath))
        using (var set = ReadConstraints(style, constraintsPath))
        using (var editor = new Editor(style, face, neutral))
        using (var editor2 = new Editor(style, face, neutral))
        {
            Console.WriteLine("constraints: {0} ({1})", set.Count, string.Join(", ", set.Kinds));
            editor.SetConstraints(set);
            editor2.SetConstraints(set); // one set, two editors
            int n = editor.VertexCount;
            var outMarkers = new double[markers.Length];
            var conf = new double[frames];
            var verts = n == 0 ? null : new double[(long)frames * n * 3];
            var reports = editor.EditSequence(0, frames, markers, outMarkers, conf, verts,
                                              new SequenceOptions { Reports = true });
            // frame by frame: bit-identical markers and reports
            var one = new double[m * 3];
            var oneOut = new double[m * 3];
            var oneVerts = n == 0 ? null : new double[n * 3];
            for (int f = 0; f < frames; f++)
            {
                Array.Copy(markers, (long)f * m * 3, one, 0, m * 3);
                FrameReport r;
                double c = editor2.EditFrame(f, one, oneOut, oneVerts, out r);
                for (int i = 0; i < m * 3; i++)
                    if (oneOut[i] != outMarkers[(long)f * m * 3 + i])
                        throw new Exception(string.Format("frame {0}: EditFrame differs from EditSequence", f));
                if (c != conf[f] || r.Confidence != c || r.Solve.Objective != reports[f].Solve.Objective ||
                    r.Solve.Residual.Length != set.Count)
                    throw new Exception(string.Format("frame {0}: EditFrame's report differs", f));
                for (int k = 0; k < set.Count; k++)
                    if (r.Solve.Residual[k] != reports[f].Solve.Residual[k])
                        throw new Exception(string.Format("frame {0}: residual {1} differs", f, k));
            }
            // no constraints again: the plain apply
            editor2.SetConstraints(null);
            var plain = new double[markers.Length];
            editor2.EditSequence(0, frames, markers, plain);
            double moved = 0;
            for (int i = 0; i < plain.Length; i++) moved = Math.Max(moved, Math.Abs(plain[i] - outMarkers[i]));
            Console.WriteLine("constraints moved the markers by up to {0:R}", moved);
            WriteOutput(outPath, frames, m, n, outMarkers, conf, verts);
            WriteReports(reportsPath, reports);
        }
        Console.WriteLine("applied with constraints to {0} frames", frames);
        return 0;
    }

    private sealed class Recorder : IProgress<double>
    {
        public readonly List<double> Seen = new List<double>();
        public Action OnReport;
        public void Report(double value)
        {
            Seen.Add(value);
            if (OnReport != null) OnReport();
        }
    }

    private static int Cancel(string stylePath, string markersPath)
    {
        int frames, m;
        double[] neutral, markers;
        ReadMarkers(markersPath, out frames, out m, out neutral, out markers);
        using (var style = Style.Load(stylePath))
        using (var editor = new Editor(style, neutral))
        {
            var full = new double[markers.Length];
            var rec = new Recorder();
            editor.EditSequence(0, frames, markers, full, null, null, new SequenceOptions { Progress = rec });
            var inv = System.Globalization.CultureInfo.InvariantCulture;
            Console.WriteLine("progress " + string.Join(" ", rec.Seen.ConvertAll(v => v.ToString("R", inv))));

            // cancelled from the first progress call
            var cts = new CancellationTokenSource();
            var rec2 = new Recorder();
            rec2.OnReport = () => cts.Cancel();
            var part = new double[markers.Length];
            for (int i = 0; i < part.Length; i++) part[i] = double.NaN;
            Expect<OperationCanceledException>("cancelled from progress",
                () => editor.EditSequence(0, frames, markers, part, null, null,
                                          new SequenceOptions { Progress = rec2, Cancellation = cts.Token }),
                e => e.CancellationToken == cts.Token && e.Message.Length > 0);
            int written = 0;
            for (int f = 0; f < frames; f++) if (!double.IsNaN(part[(long)f * m * 3])) written++;
            Console.WriteLine("cancelled after {0} call(s) at {1}; frames written {2}", rec2.Seen.Count,
                              rec2.Seen.Count > 0 ? rec2.Seen[0].ToString("R", inv) : "-", written);
            Expect<OperationCanceledException>("cancelled before the call",
                () => editor.EditSequence(0, frames, markers, part, null, null,
                                          new SequenceOptions { Cancellation = cts.Token }), e => true);
            var rec3 = new Recorder();
            rec3.OnReport = () => { throw new TimeZoneNotFoundException("thrown by the progress handler"); };
            Expect<TimeZoneNotFoundException>("exception from progress",
                () => editor.EditSequence(0, frames, markers, part, null, null, new SequenceOptions { Progress = rec3 }),
                e => rec3.Seen.Count == 1);
            // a call on the editor from its own progress handler: refused, saying what happened
            var rec4 = new Recorder();
            var first = new double[m * 3];
            Array.Copy(markers, first, first.Length);
            rec4.OnReport = () => editor.EditFrame(0, first, new double[m * 3]);
            Expect<InvalidOperationException>("re-entered from progress",
                () => editor.EditSequence(0, frames, markers, part, null, null, new SequenceOptions { Progress = rec4 }),
                e => rec4.Seen.Count == 1 && e.Message.Contains("while another call on this Editor was running")
                     && e.Message.Contains("progress handler") && !e.Message.Contains("another thread"));
            // after the stops the editor gives what it gave before, with no progress left set
            var again = new double[markers.Length];
            editor.EditSequence(0, frames, markers, again);
            bool same = true;
            for (int i = 0; i < again.Length; i++) same &= again[i] == full[i];
            if (same && rec.Seen.Count == rec.Seen.Count) Console.WriteLine("ok editor after cancellation");
            else { Console.WriteLine("FAIL editor after cancellation"); _failures++; }
        }
        return _failures == 0 ? 0 : 1;
    }

    private static int BadConstraints(string stylePath)
    {
        using (var style = Style.Load(stylePath))
        {
            int m = style.MarkerCount;
            Expect<ArgumentNullException>("null style", () => new ConstraintSet(null), Param("style"));
            var set = new ConstraintSet(style);
            Expect<ArgumentException>("unknown marker name", () => set.AddMarkerDistance("no_such", "chin_C"), Param("a"));
            Expect<ArgumentOutOfRangeException>("marker index out of range",
                                                () => set.AddMarkerPosition(m, new double[3]), Param("marker"));
            Expect<ArgumentException>("short target", () => set.AddMarkerPosition(0, new double[2]), Param("target"));
            Expect<ArgumentException>("ragged trajectory", () => set.AddMarkerTrajectory(0, 0, new double[4]),
                                      Param("targets"));
            Expect<ArgumentException>("value and scale", () => set.AddMouthWidth(1.0, 1.0), Param("scale"));
            Expect<ArgumentException>("same marker twice", () => set.AddMarkerDistance(3, 3), Param("b"));
            Expect<ArgumentException>("unknown region", () => set.AddRegions(new[] { "elbow" }), Param("regions"));
            Expect<CgpException>("NaN weight", () => set.AddMouthWidth(null, 1.1, double.NaN),
                                 Status(CgpStatus.NonFinite));
            Expect<CgpException>("negative weight", () => set.AddMouthHeight(null, 1.1, -1.0),
                                 Status(CgpStatus.InvalidArg));
            Expect<CgpException>("empty frame range", () => set.AddEyeOpenness(Side.Left, null, 0.5, 1.0, 5, 5),
                                 Status(CgpStatus.InvalidArg));
            Expect<CgpException>("NaN target", () => set.AddMarkerPosition(0, new[] { 0.0, double.NaN, 0.0 }),
                                 Status(CgpStatus.NonFinite));
            Expect<CgpException>("timeline end before start", () => set.AddTimeline(10, 5),
                                 Status(CgpStatus.InvalidArg));
            if (set.Count != 0) { Console.WriteLine("FAIL failed adds changed the set: {0}", set.Count); _failures++; }
            else Console.WriteLine("ok failed adds leave the set empty");
            set.AddMouthWidth(null, 1.2).AddEyeOpenness(Side.Right, null, 0.8);
            using (var editor = new Editor(style))
            {
                editor.SetConstraints(set);
                Expect<InvalidOperationException>("add while set on an editor", () => set.AddKeepSpeech(), e => true);
                set.Dispose(); // the editor keeps the list alive
                var x = style.SourceNeutral;
                var y = new double[x.Length];
                FrameReport r;
                editor.EditFrame(0, x, y, null, out r);
                if (r.Solve.ConstraintCount == 2) Console.WriteLine("ok editor after its constraints' Dispose");
                else { Console.WriteLine("FAIL constraint count {0}", r.Solve.ConstraintCount); _failures++; }
                Expect<ObjectDisposedException>("disposed set", () => { var unused = set.Count; }, e => true);
                editor.SetConstraints(null);
                var seq = new double[x.Length];
                Expect<ArgumentOutOfRangeException>("negative threads",
                    () => editor.EditSequence(0, 1, x, seq, null, null, new SequenceOptions { Threads = -1 }),
                    Param("options"));
            }
            var other = new ConstraintSet(style);
            other.AddMarkerPosition(m - 1, new double[3]);
            using (var editor = new Editor(style))
            {
                editor.SetConstraints(other);
                other.Dispose();
            }
            Console.WriteLine("ok a set outlives or dies with its editor");
        }
        Console.WriteLine(_failures == 0 ? "all bad-constraint checks passed" : _failures + " bad-constraint checks failed");
        return _failures == 0 ? 0 : 1;
    }

    // CGPQ (engine_bindings.read_reports)
    private static void WriteReports(string path, FrameReport[] reports)
    {
        int c = reports.Length == 0 ? 0 : reports[0].Solve.ConstraintCount;
        using (var w = new BinaryWriter(File.Create(path)))
        {
            w.Write(new[] { 'C', 'G', 'P', 'Q' });
            w.Write((uint)reports.Length); w.Write((uint)c); w.Write(0u);
            foreach (var r in reports)
            {
                var s = r.Solve;
                foreach (var v in new[] { r.Confidence, r.GuardFactor, r.Variance, r.Novelty, (double)(int)s.Method,
                                          s.Iterations, s.Rounds, s.AllMet ? 1 : 0, s.Blend, s.Objective,
                                          r.Rig == null ? double.NaN : r.Rig.Residual,
                                          r.Rig == null ? -1 : r.Rig.Iterations })
                    w.Write(v);
                foreach (var a in new[] { s.Residual, s.Weight, s.Requested, s.Tolerance })
                    for (int k = 0; k < c; k++) w.Write(a[k]);
                foreach (var a in new[] { s.Active, s.Met, s.Exact })
                    for (int k = 0; k < c; k++) w.Write(a[k] ? 1.0 : 0.0);
            }
        }
    }

    // ---- files (examples/embed's formats) ----
    private static void ReadMarkers(string path, out int frames, out int m, out double[] neutral, out double[] markers)
    {
        using (var r = new BinaryReader(File.OpenRead(path)))
        {
            if (new string(r.ReadChars(4)) != "CGPM") throw new Exception(path + ": not a CGPM file");
            frames = (int)r.ReadUInt32();
            m = (int)r.ReadUInt32();
            bool hasNeutral = r.ReadUInt32() != 0;
            neutral = hasNeutral ? ReadDoubles(r, m * 3) : null;
            markers = ReadDoubles(r, frames * m * 3);
        }
    }

    private static void ReadMesh(string path, out double[] V, out long[] faces, out long[] markerVertices)
    {
        using (var r = new BinaryReader(File.OpenRead(path)))
        {
            if (new string(r.ReadChars(4)) != "CGPR") throw new Exception(path + ": not a CGPR file");
            int n = (int)r.ReadUInt32(), nf = (int)r.ReadUInt32(), nm = (int)r.ReadUInt32();
            V = ReadDoubles(r, n * 3);
            faces = new long[nf * 3];
            for (int i = 0; i < faces.Length; i++) faces[i] = r.ReadInt64();
            markerVertices = new long[nm];
            for (int i = 0; i < nm; i++) markerVertices[i] = r.ReadInt64();
        }
    }

    private static double[] ReadDoubles(BinaryReader r, int count)
    {
        var a = new double[count];
        for (int i = 0; i < count; i++) a[i] = r.ReadDouble();
        return a;
    }

    private static void WriteOutput(string path, int frames, int m, int n, double[] markers, double[] conf, Array verts)
    {
        using (var w = new BinaryWriter(File.Create(path)))
        {
            w.Write(new[] { 'C', 'G', 'P', 'O' });
            w.Write((uint)frames);
            w.Write((uint)m);
            w.Write((uint)n);
            foreach (var v in markers) w.Write(v);
            foreach (var v in conf) w.Write(v);
            if (verts != null)
                foreach (var v in verts) w.Write(Convert.ToDouble(v));
        }
    }
}
