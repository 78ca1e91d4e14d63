// The C# binding's test driver, run by tests/python/test_csharp.py (`make test-csharp`):
//   CgpTest.exe abi <abi_probe output>            struct sizes / offsets agree with the C compiler's
//   CgpTest.exe apply <style> <markers.bin> <face.cgpf|-> <out.bin> [f32]
//                                                   the style applied to a sequence, written for Python to compare
//   CgpTest.exe bad <style> <newer> <damaged> <face.cgpf>  bad input raises the right exception
//   CgpTest.exe weights <style> <rig.bin> <weights.bin> <out.bin>
//                                                   the weights path (a rig's weights in and out), and its bad input
// The binary formats are examples/embed's (CGPM markers, CGPO output), read by test_embed.py's helpers; face
// files are saved from Python (cgp.Face).
using System;
using System.Collections.Generic;
using System.IO;
using System.Runtime.InteropServices;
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
            if (args.Length == 5 && args[0] == "weights") return Weights(args[1], args[2], args[3], args[4]);
        }
        catch (Exception e)
        {
            Console.Error.WriteLine("CgpTest: " + e);
            return 1;
        }
        Console.Error.WriteLine("usage: CgpTest.exe abi|apply|bad ...");
        return 2;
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
    private static int Weights(string stylePath, string rigPath, string weightsPath, string outPath)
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
                                 Status(CgpStatus.NonFinite));
            Expect<ArgumentException>("short weights", () => editor.EditFrameWeights(0, new double[K - 1], new double[K]),
                                      Param("weightsIn"));

            var wOut = new double[F * K];
            var mOut = new double[F * M * 3];
            var conf = new double[F];
            editor.EditSequenceWeights(0, F, w, wOut, mOut, conf);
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
