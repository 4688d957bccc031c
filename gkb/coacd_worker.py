"""CoACD in a child process, under a memory cap and a time limit.

CoACD is C++: on some inputs (self-intersecting unions of hulls, for instance) it allocates
until the machine runs out of memory, and then either the process dies of ``std::bad_alloc``
or the kernel's OOM killer takes it, a Hydra sweep and its knowledge base with it. gkb
therefore runs each decomposition in a child Python process (``python -m gkb.coacd_worker``)
whose address space is capped (``RLIMIT_AS``) and which is killed after a time limit; a child
that fails in either way becomes a :class:`~gkb.errors.DecompositionError` naming the mesh and
the limit, and the parent goes on.

Protocol: the parent writes an ``.npz`` with ``vertices``, ``faces``, ``kwargs`` (JSON) and
``budget`` (bytes of address space the child may add to what it has after importing CoACD) to
the child's stdin; the child answers with an ``.npz`` of ``v0, f0, v1, f1, ...`` on stdout.

Limits: ``decompose.memory_gib`` and ``decompose.timeout_s`` in the Hydra config, which set
``GKB_COACD_MEMORY`` (GiB; default 4, or half the machine's memory if that is less; CoACD took
90 MB for the 29 pieces of pybullet_data's mug) and
``GKB_COACD_TIMEOUT`` (s; default 600) in the environment.
"""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys

import numpy as np

from gkb.errors import DecompositionError

_GIB = 1024**3


class CoacdTimeout(DecompositionError):
    """CoACD did not finish within its time limit (not worth a second, longer try)."""

#: what else a user can do about a mesh CoACD cannot decompose within its limits (gkb has no
#: setting for CoACD's own parameters)
_SIMPLER = ("give a simpler mesh (fewer faces, closed), or one made of closed convex parts, which are its pieces "
            "without CoACD")

#: what a child that hit its address-space cap says (C++, Python, OpenMP's thread stacks)
_OUT_OF_MEMORY = ("bad_alloc", "MemoryError", "Cannot allocate memory", "Thread creation failed",
                  "pthread_create has failed")


def _env_positive(name: str, unit: str) -> float | None:
    """The positive number in environment variable ``name``, or None when it is not set."""
    raw = os.environ.get(name)
    if not raw:
        return None
    try:
        value = float(raw)
    except ValueError:
        raise DecompositionError(f"{name} must be a number of {unit}, not {raw!r}") from None
    if not value > 0:
        raise DecompositionError(f"{name} must be > 0 {unit}, not {raw!r}")
    return value


def memory_budget() -> int:
    """Bytes of address space a CoACD child may take (``GKB_COACD_MEMORY`` in GiB)."""
    gib = _env_positive("GKB_COACD_MEMORY", "GiB")
    if gib is not None:
        return int(gib * _GIB)
    try:
        total = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    except (ValueError, OSError, AttributeError):
        total = 8 * _GIB
    return int(min(0.5 * total, 4 * _GIB))


def time_limit() -> float:
    """Seconds a CoACD child may run (``GKB_COACD_TIMEOUT``, default 600)."""
    t = _env_positive("GKB_COACD_TIMEOUT", "seconds")
    return 600.0 if t is None else t


def run(vertices: np.ndarray, faces: np.ndarray, kwargs: dict, label: str,
        budget: int | None = None, timeout: float | None = None) -> list[tuple[np.ndarray, np.ndarray]]:
    """``coacd.run_coacd(Mesh(vertices, faces), **kwargs)`` in a capped child process: its
    parts as (vertices, faces) arrays."""
    budget = memory_budget() if budget is None else int(budget)
    timeout = time_limit() if timeout is None else float(timeout)
    buf = io.BytesIO()
    np.savez(buf, vertices=np.ascontiguousarray(vertices, np.float64), faces=np.ascontiguousarray(faces, np.int32),
             kwargs=np.array(json.dumps(kwargs)), budget=np.array(budget, np.int64))
    try:
        proc = subprocess.run([sys.executable, "-m", "gkb.coacd_worker"], input=buf.getvalue(), capture_output=True,
                              timeout=timeout)
    except subprocess.TimeoutExpired:
        raise CoacdTimeout(f"CoACD did not finish {label} within {timeout:.3g} s: allow it longer "
                           f"(decompose.timeout_s or GKB_COACD_TIMEOUT), or {_SIMPLER}") from None
    err = proc.stderr.decode("utf-8", "replace").strip().splitlines()
    if proc.returncode != 0:
        last = err[-1] if err else f"exit status {proc.returncode}"
        text = "\n".join(err)
        if any(k in text for k in _OUT_OF_MEMORY) or proc.returncode in (-9, 137):
            raise DecompositionError(f"CoACD ran out of memory on {label} (limit {budget / _GIB:.3g} GiB): allow "
                                     f"it more (decompose.memory_gib or GKB_COACD_MEMORY), or {_SIMPLER}")
        raise DecompositionError(f"CoACD failed on {label}: {last}")
    with np.load(io.BytesIO(proc.stdout)) as z:
        n = len(z.files) // 2
        return [(z[f"v{i}"], z[f"f{i}"]) for i in range(n)]


def _cap_address_space(budget: int) -> None:
    """Cap this process's address space at what it uses now plus ``budget`` bytes. Where the
    platform cannot tell what it uses or cannot cap it (no ``/proc``, no ``resource``), the
    time limit is the only limit."""
    try:
        import resource  # noqa: PLC0415

        with open("/proc/self/statm") as f:  # the address space CoACD starts from
            used = int(f.read().split()[0]) * os.sysconf("SC_PAGE_SIZE")
        limit = used + budget
        resource.setrlimit(resource.RLIMIT_AS, (limit, limit))
    except (ImportError, OSError, ValueError):
        pass


def _child() -> int:
    import coacd  # noqa: PLC0415

    if hasattr(coacd, "set_log_level"):
        coacd.set_log_level("error")
    with np.load(io.BytesIO(sys.stdin.buffer.read())) as z:
        vertices, faces = z["vertices"], z["faces"]
        kwargs = json.loads(str(z["kwargs"]))
        budget = int(z["budget"])
    _cap_address_space(budget)
    parts = coacd.run_coacd(coacd.Mesh(vertices, faces), **kwargs)
    out = io.BytesIO()
    np.savez(out, **{k: v for i, (vs, fs) in enumerate(parts)
                     for k, v in ((f"v{i}", np.asarray(vs, np.float64)), (f"f{i}", np.asarray(fs, np.int64)))})
    sys.stdout.buffer.write(out.getvalue())
    sys.stdout.buffer.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(_child())
