"""Attack pass 6: progress callbacks that call back into the object whose call is running. Each used to hang
for ever (a non-reentrant lock taken again by the thread holding it) or, on the C editor, crash
(set_rig(None) from the callback freed the running call's rig buffers); now the inner call raises
cgp.errors.StateError naming the object, the outer call stops with that exception, and the object works
normally afterwards with the same bits as before. Each case runs in a subprocess with a timeout so that a
regression fails the test instead of hanging the suite."""
import subprocess
import sys
import textwrap

import pytest

SETUP = textwrap.dedent("""
    import numpy as np, cgp
    from cgp import sample
    from cgp.errors import StateError
    rng = np.random.default_rng(3)

    def deformer():
        x, y = np.meshgrid(np.linspace(0, 1, 8), np.linspace(0, 1, 8))
        V = np.stack([x.ravel(), y.ravel(), 0.1 * np.sin(3 * x.ravel())], 1)
        F = np.array([(j * 8 + i, j * 8 + i + 1, (j + 1) * 8 + i) for j in range(7) for i in range(7)] +
                     [(j * 8 + i + 1, (j + 1) * 8 + i + 1, (j + 1) * 8 + i) for j in range(7) for i in range(7)])
        handles = np.array([0, 7, 56, 63, 27], dtype=np.int64)
        return cgp.ThinShellDeformer(V, F, handles), V[handles][None] + 0.1 * rng.random((600, 5, 3))

    def learnt():
        seq = sample.sequence(0, frames=600)
        s = cgp.EditSession(seq)
        wave = 0.6 * np.sin(np.arange(seq.n_markers) * 0.7)[:, None] * np.array([0.3, 1.0, 0.2])
        for f in range(0, 60, 10):
            s.edit(f, seq.markers[f] + wave * (1 + 0.02 * f))
        return seq, s.learn(max_iter=30)

    def expect_state_error(run, inner_calls, name):
        seen = []
        def cb(fraction):
            for inner in inner_calls:
                try:
                    inner()
                except StateError as e:
                    seen.append(str(e))
                else:
                    raise AssertionError("the inner call was not refused")
        run(cb)
        assert len(seen) == 3 * len(inner_calls), seen  # 600 frames: 3 blocks of 256
        assert all(name in m for m in seen), seen
""")

CASES = {
    "deformer": """
        d, H = deformer()
        ref = d.deform_sequence(H)
        expect_state_error(lambda cb: d.deform_sequence(H, progress=cb),
                           [lambda: d.deform(H[0]), lambda: d.deform_sequence(H[:2])], "ThinShellDeformer")
        np.testing.assert_array_equal(d.deform_sequence(H), ref)
        # the binding's own object (no Python lock in front of it)
        expect_state_error(lambda cb: d._d.deform_batch(H, None, 0, False, cb),
                           [lambda: d._d.deform(H[0], None)], "Deformer")
        np.testing.assert_array_equal(d._d.deform(H[0], None), ref[0])
    """,
    "rig": """
        seq, style = learnt()
        rig = seq.rig
        ref = rig.solve_weights(seq.markers)
        expect_state_error(lambda cb: rig.solve_weights(seq.markers, progress=cb),
                           [lambda: rig.solve_weights(seq.markers[:2])], "InverseRig")
        np.testing.assert_array_equal(rig.solve_weights(seq.markers), ref)
    """,
    "editor": """
        seq, style = learnt()
        ed = cgp.Editor(style)
        ref = ed.edit_sequence(seq.markers)[0]
        expect_state_error(lambda cb: ed.edit_sequence(seq.markers, progress=cb),
                           [lambda: ed.edit_frame(0, seq.markers[0]), lambda: ed.set_rig(None),
                            lambda: ed.set_key_frames(None)], "Editor")
        np.testing.assert_array_equal(ed.edit_sequence(seq.markers)[0], ref)
        # the C editor itself (what C, C# and JS hosts see): every non-const call refused, the running call
        # unchanged (before: set_rig(None) here freed its rig buffers and the next block crashed)
        ed.set_rig(seq.rig)
        W = np.ascontiguousarray(seq.weights)
        wref = ed._c.edit_sequence_weights(W, 0, False, 2, None)[0]
        c = ed._c
        try:
            c.edit_sequence_weights(W, 0, False, 2, lambda f: c.set_rig(None))
        except StateError as e:
            assert str(e).startswith("editor: called from its own progress callback"), e
        else:
            raise AssertionError("set_rig(None) from the callback was not refused")
        expect_state_error(lambda cb: c.edit_sequence(seq.markers, 0, False, 2, cb),
                           [lambda: c.edit_sequence(seq.markers[:2], 0, False, 1, None),
                            lambda: c.edit_frame(0, seq.markers[0], False)], "progress callback")
        np.testing.assert_array_equal(ed._c.edit_sequence_weights(W, 0, False, 1, None)[0], wref)
    """,
    "style": """
        seq, style = learnt()
        ref = style.apply(seq, mesh=False).markers
        expect_state_error(lambda cb: style.apply(seq, mesh=False, progress=cb),
                           [lambda: style.apply(seq, mesh=False)], "StyleModel")
        np.testing.assert_array_equal(style.apply(seq, mesh=False).markers, ref)
    """,
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_progress_callback_reentering_its_object_is_refused(case):
    code = SETUP + textwrap.dedent(CASES[case]) + "\nprint('done')\n"
    try:
        r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=240)
    except subprocess.TimeoutExpired:
        pytest.fail(f"{case}: the re-entered call hung (deadlock)")
    assert r.returncode == 0 and r.stdout.strip().endswith("done"), (r.returncode, r.stdout[-2000:],
                                                                      r.stderr[-3000:])
