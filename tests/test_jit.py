"""The JIT cache: private, keyed by the C source, written atomically, no shell."""

from __future__ import annotations

import os
import signal
import subprocess
import time

import casadi as ca
import numpy as np
import pytest

import visctrl as vc
from visctrl.backends import jit


def _square() -> ca.Function:
    x = ca.SX.sym("x", 2)
    return ca.Function("square_test", [x], [x * x])


@pytest.fixture
def cache(tmp_path, monkeypatch):
    path = tmp_path / "cache"
    monkeypatch.setenv("VISCTRL_CACHE_DIR", str(path))
    return path


pytestmark = pytest.mark.skipif(jit.compiler() is None, reason="no C compiler")


def test_compiles_into_a_private_folder_and_reuses_it(cache, monkeypatch):
    fn = jit.compiled_function(_square())
    np.testing.assert_allclose(np.array(fn([3.0, 4.0])).ravel(), [9.0, 16.0])
    assert oct(cache.stat().st_mode & 0o777) == "0o700"
    objects = list(cache.glob("*.so"))
    assert len(objects) == 1 and not list(cache.glob("tmp*"))

    def no_compiler(*args, **kwargs):
        raise AssertionError("the compiler ran again")

    monkeypatch.setattr(subprocess, "Popen", no_compiler)
    again = jit.compiled_function(_square())
    np.testing.assert_allclose(np.array(again([1.0, 2.0])).ravel(), [1.0, 4.0])
    assert jit.clear_cache() == 1 and not list(cache.iterdir())


def test_a_folder_others_can_write_is_refused(cache):
    cache.mkdir(mode=0o700)
    os.chmod(cache, 0o777)
    with pytest.raises(jit.CacheError, match="writable by group or others"):
        jit.compiled_function(_square())
    os.chmod(cache, 0o720)
    with pytest.raises(jit.CacheError, match="writable by group or others"):
        jit.cache_dir()


@pytest.mark.skipif(os.getuid() != 0, reason="needs root to give a folder to another user")
def test_a_folder_of_another_user_is_refused(cache):
    cache.mkdir(mode=0o700)
    os.chown(cache, 65534, 65534)
    with pytest.raises(jit.CacheError, match="owned by uid 65534"):
        jit.compiled_function(_square())


def test_a_parent_others_can_write_is_refused(tmp_path, monkeypatch):
    shared = tmp_path / "shared"
    shared.mkdir()
    os.chmod(shared, 0o777)  # not sticky: anyone may rename our folder away
    monkeypatch.setenv("VISCTRL_CACHE_DIR", str(shared / "jit"))
    with pytest.raises(jit.CacheError, match="writable by others and not sticky"):
        jit.cache_dir()
    os.chmod(shared, 0o1777)  # sticky, as /tmp is: only we may rename our entries
    assert jit.cache_dir() == shared / "jit"


def test_a_symbolic_link_is_refused(cache, tmp_path):
    real = tmp_path / "elsewhere"
    real.mkdir(mode=0o700)
    cache.symlink_to(real)
    with pytest.raises(jit.CacheError, match="symbolic link"):
        jit.cache_dir()


def test_a_path_with_spaces_and_shell_characters_runs_nothing(tmp_path, monkeypatch):
    odd = tmp_path / "a b;touch INJECTED;c $(touch INJECTED2)"
    monkeypatch.setenv("VISCTRL_CACHE_DIR", str(odd))
    monkeypatch.chdir(tmp_path)
    fn = jit.compiled_function(_square())
    np.testing.assert_allclose(np.array(fn([2.0, 0.5])).ravel(), [4.0, 0.25])
    assert list(odd.glob("*.so"))
    planted = [p for p in tmp_path.rglob("INJECTED*")]
    assert planted == [] and not os.path.exists("INJECTED")


def test_a_compiled_run_with_an_odd_tmpdir_runs_nothing(tmp_path, monkeypatch):
    odd = tmp_path / "t m p;touch INJECTED;$(touch INJECTED2)"
    odd.mkdir()
    monkeypatch.setenv("TMPDIR", str(odd))
    monkeypatch.setenv("VISCTRL_CACHE_DIR", str(odd / "jit cache"))
    monkeypatch.chdir(tmp_path)
    import tempfile

    monkeypatch.setattr(tempfile, "tempdir", None)  # read TMPDIR again
    sc = vc.Scenario.paper().replace(simulation={"duration": 0.01})
    c = vc.compile(vc.kinematic_loop(sc))
    _, sig, _ = c.run(sc.simulation.time)
    assert c.jit and np.isfinite(sig["xs[0]"]).all()
    assert [p for p in tmp_path.rglob("INJECTED*")] == []


def test_stale_temporary_files_are_removed(cache):
    cache.mkdir(mode=0o700)
    stale = cache / "tmp-left-over.c"
    stale.write_text("int x;")
    os.utime(stale, (0, 0))
    jit.compiled_function(_square())
    assert not stale.exists()


def test_an_interrupt_while_compiling_is_not_swallowed(cache, monkeypatch):
    def interrupted(*args, **kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(subprocess, "Popen", interrupted)
    with pytest.raises(KeyboardInterrupt):
        vc.compile(vc.kinematic_loop()).prepare()


def test_a_failing_compiler_falls_back_to_the_virtual_machine(cache, monkeypatch):
    monkeypatch.setenv("CC", "false")
    c = vc.compile(vc.kinematic_loop())
    with pytest.warns(RuntimeWarning, match="JIT compilation failed"):
        c.prepare()
    assert not c.jit


def _damaged(path, data: bytes) -> None:
    # A new file in its place, as a copy cut short leaves it: changing the file
    # in place would change the pages this process may still have mapped.
    fresh = path.with_name("damaged-" + path.name)
    fresh.write_bytes(data)
    os.chmod(fresh, 0o700)
    os.replace(fresh, path)


def _truncate(path):
    _damaged(path, path.read_bytes()[:1000])


def _flip_a_byte(path):
    data = bytearray(path.read_bytes())
    data[len(data) // 2] ^= 0xFF
    _damaged(path, bytes(data))


def test_a_truncated_object_is_compiled_again_before_a_run_loads_it(cache):
    sc = vc.Scenario.paper().replace(simulation={"duration": 0.01})
    _, first, _ = vc.compile(vc.kinematic_loop(sc)).run(sc.simulation.time)
    (obj,) = cache.glob("*.so")
    _truncate(obj)
    c = vc.compile(vc.kinematic_loop(sc))
    with pytest.warns(RuntimeWarning, match="damaged"):
        _, again, _ = c.run(sc.simulation.time)
    assert c.jit
    np.testing.assert_array_equal(again["xs[0]"], first["xs[0]"])
    (rebuilt,) = cache.glob("*.so")
    assert rebuilt != obj and rebuilt.stat().st_size > 1000


@pytest.mark.parametrize("damage", [_truncate, _flip_a_byte])
def test_a_damaged_object_is_removed_and_built_again(cache, damage):
    jit.compiled_function(_square())
    (obj,) = cache.glob("*.so")
    damage(obj)
    with pytest.warns(RuntimeWarning, match=f"{obj.name}: damaged"):
        fn = jit.compiled_function(_square())
    np.testing.assert_allclose(np.array(fn([3.0, 0.5])).ravel(), [9.0, 0.25])
    (rebuilt,) = cache.glob("*.so")
    assert rebuilt != obj
    # The name records the hash of the bytes it was built with.
    assert jit._digest(rebuilt) == rebuilt.name[: -len(".so")].rsplit("-", 1)[1]


def test_an_object_without_its_hash_is_built_again(cache, monkeypatch):
    jit.compiled_function(_square())
    (obj,) = cache.glob("*.so")
    unrecorded = obj.with_name(obj.name.rsplit("-", 1)[0] + ".so")  # no hash in its name
    os.replace(obj, unrecorded)
    fn = jit.compiled_function(_square())
    np.testing.assert_allclose(np.array(fn([2.0, 1.0])).ravel(), [4.0, 1.0])
    (rebuilt,) = cache.glob("*.so")
    assert rebuilt.name.startswith(unrecorded.stem + "-") and not unrecorded.exists()


def test_a_link_or_a_fifo_in_place_of_an_object_is_refused(cache, tmp_path):
    jit.compiled_function(_square())
    (obj,) = cache.glob("*.so")
    real = tmp_path / "elsewhere.so"
    os.replace(obj, real)
    obj.symlink_to(real)
    with pytest.raises(jit.CacheError, match="not a regular file of yours"):
        jit.compiled_function(_square())
    obj.unlink()
    os.mkfifo(obj, 0o600)  # a FIFO would hold an open for reading until written to
    with pytest.raises(jit.CacheError, match="not a regular file of yours"):
        jit.compiled_function(_square())


def test_cache_clear_removes_the_objects_and_their_records(cache):
    jit.compiled_function(_square())
    assert jit.clear_cache() == 1
    assert list(cache.iterdir()) == []


def _slow_compiler(tmp_path, monkeypatch):
    """A compiler that runs a pass for a minute; returns the file that gets the pass's pid."""
    pid_file = tmp_path / "child.pid"
    cc = tmp_path / "slow-cc"
    cc.write_text(f'#!/bin/sh\nsleep 60 &\necho $! > "{pid_file}"\nwait\n')
    cc.chmod(0o755)
    monkeypatch.setenv("CC", str(cc))
    return pid_file


def test_a_compiler_that_hangs_is_stopped_with_its_children(cache, tmp_path, monkeypatch):
    pid_file = _slow_compiler(tmp_path, monkeypatch)
    monkeypatch.setattr(jit, "COMPILE_TIMEOUT_S", 0.5)
    start = time.monotonic()
    with pytest.raises(RuntimeError, match=r"ran past 0.5 s and was stopped"):
        jit.compiled_function(_square())
    assert time.monotonic() - start < 5
    started = pid_file.read_text().strip() if pid_file.exists() else ""
    assert not started or _gone(int(started))  # (on a loaded machine it may not have started)
    assert not list(cache.glob("tmp*"))
    with pytest.warns(RuntimeWarning, match="ran past 0.5 s"):
        _, compiled = jit.compiled_or_virtual(_square())
    assert not compiled


def test_an_interrupt_while_compiling_stops_the_compiler_with_its_children(
    cache, tmp_path, monkeypatch
):
    pid_file = _slow_compiler(tmp_path, monkeypatch)

    def interrupt(signum, frame):
        if pid_file.exists() and pid_file.read_text().strip():  # once its pass runs
            raise KeyboardInterrupt

    previous = signal.signal(signal.SIGALRM, interrupt)
    try:
        signal.setitimer(signal.ITIMER_REAL, 0.1, 0.1)
        with pytest.raises(KeyboardInterrupt):
            jit.compiled_function(_square())
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)
    assert _gone(int(pid_file.read_text()))
    assert not list(cache.glob("tmp*"))


def _gone(pid: int) -> bool:
    """Whether ``pid`` has exited (a zombie no parent reaps has exited too)."""
    for _ in range(50):
        try:
            with open(f"/proc/{pid}/stat") as fh:
                if fh.read().rsplit(")", 1)[1].split()[0] == "Z":
                    return True
        except FileNotFoundError:
            return True
        time.sleep(0.02)
    return False


def test_a_compiler_that_refuses_the_fast_flags_builds_without_them(cache, tmp_path, monkeypatch):
    # A compiler that does not know jit.FAST_FLAGS (which only speed the
    # object up) still builds it, without them.
    log, real = tmp_path / "calls", jit.compiler()
    cc = tmp_path / "old-cc"
    refused = " ".join(f'"{flag}"' for flag in jit.FAST_FLAGS)
    cc.write_text(
        "#!/bin/sh\n"
        f'echo "$*" >> "{log}"\n'
        f'for a in "$@"; do for f in {refused}; do\n'
        '  [ "$a" = "$f" ] && { echo "unknown flag $a" >&2; exit 1; }\n'
        "done; done\n"
        f'exec "{real}" "$@"\n'
    )
    cc.chmod(0o755)
    monkeypatch.setenv("CC", str(cc))
    fn = jit.compiled_function(_square())
    np.testing.assert_allclose(np.array(fn([3.0, 0.5])).ravel(), [9.0, 0.25])
    first, second = log.read_text().splitlines()
    assert all(f in first.split() and f not in second.split() for f in jit.FAST_FLAGS)


def test_the_compiled_loops_flags_change_no_result(cache):
    # The chunks' optimisation (and the flags kept with every object) give
    # the results of plain -O2, bit for bit: no value-changing optimisation.
    from visctrl.run.batch import compiled_for, scenario_vectors

    sc = vc.Scenario.paper("dynamic")
    x0, p = scenario_vectors(compiled_for(sc, jit=False), sc)
    fn = vc.compile(vc.build_loop(sc), jit=False)._chunk_functions()[64]
    args = (
        x0,
        np.full(fn.size1_in(1), np.nan),
        1e-3 * np.arange(64.0),
        np.full(64, 1e-3),
        np.zeros((fn.size1_in(4), 64)),
        np.repeat(p[:, None], 64, axis=1),
    )
    plain = jit.compiled_function(fn, flags=("-O2",))
    chosen = jit.compiled_function(fn, flags=jit.LOOP_FLAGS)
    assert jit.LOOP_FLAGS != ("-O2",)
    for a, b in zip(plain(*args), chosen(*args), strict=True):
        assert np.isfinite(np.array(a)).all()
        np.testing.assert_array_equal(np.array(b), np.array(a))


def _thread_map(parallelization: str = "thread") -> ca.Function:
    x = ca.SX.sym("x", 2)
    f = ca.Function("thread_test", [x], [ca.sin(x) * x[::-1]])
    return f.map(6, parallelization, 2) if parallelization == "thread" else f.map(6)


@pytest.mark.skipif(os.name != "posix", reason="POSIX threads")
@pytest.mark.parametrize("start", ["started", "refused"])
def test_a_thread_maps_shares_run_in_the_caller_where_their_threads_cannot_start(cache, start):
    # A refused start (a process at its thread limit) is simulated by a
    # pthread_create that fails; CasADi's own code would join a handle it
    # never got.  Every share is computed, as the serial map computes it.
    F = _thread_map()
    gen = ca.CodeGenerator("thread_test.c", {"with_header": False})
    gen.add(F)
    refuse = "#define pthread_create(t, attr, f, a) 11\n" if start == "refused" else ""
    cache.mkdir(mode=0o700)
    so = jit._build(jit.compiler(), jit.THREAD_PRELUDE + refuse + gen.dump(), cache, "t-")
    X = np.arange(12.0).reshape(2, 6) / 7.0
    got = np.array(ca.external(F.name(), str(so))(X))
    np.testing.assert_array_equal(got, np.array(_thread_map("serial")(X)))


def test_a_thread_map_is_compiled_with_the_prelude(cache, monkeypatch):
    built = []
    real = jit._build

    def spy(cc, source, *args, **kwargs):
        built.append(source)
        return real(cc, source, *args, **kwargs)

    monkeypatch.setattr(jit, "_build", spy)
    X = np.arange(12.0).reshape(2, 6) / 7.0
    F = _thread_map()
    serial = np.array(_thread_map("serial")(X))
    np.testing.assert_array_equal(np.array(jit.compiled_function(F)(X)), serial)
    jit.compiled_function(_square())
    assert built[0].startswith(jit.THREAD_PRELUDE) == (os.name == "posix")
    assert not built[1].startswith(jit.THREAD_PRELUDE)  # no thread map, no prelude
