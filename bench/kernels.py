"""Row kernels: how a plugin's formulas are written once and run by every path.

A plugin (plant, reward, learner) that can be compiled writes its math as **row kernels**:
numba functions that compute one experiment (row ``b``) of one step. Its batched Python methods
(what the runner's Python loop, the Gymnasium environments and the tests call) loop the rows
through those kernels (:func:`step_rows`, :func:`reward_rows`, :func:`act_rows`, ...), and the
compiled trial loop (:mod:`bench.run.compiled`) calls the very same kernels, one row through all
its trials. There is no second copy of a formula to keep in step: an edit of a kernel (or of a
function it calls) changes both paths, and the results under one cell key cannot depend on
which path ran.

The loops belong to the harness and know no plugin: each is a template whose calls name the
kernels it runs (``step``, ``reward``, ``act``, ...), and :func:`compose` binds those names to
a plugin's kernels, which numba then compiles into the loop as if written there. The cached
code carries the digest of the kernels' sources, so an edit of a plugin compiles the loops
that use it afresh, and only those.

The protocol, all optional (a plugin without it keeps the runner's Python loop):

- ``plant.kernel() -> PlantKernel | None``: ``step(state, b, x, u, x_next, events)`` (writes
  the next state and the step's events, e.g. a reached goal, ``(E,)``) and optionally
  ``observe(state, b, x, obs)`` (what the learner sees; default: the state itself);
- ``reward.kernel() -> RewardKernel | None``: ``row(state, b, x, u, x_next, events, parts) ->
  r`` (writes the reward's additive parts, the first of which are the stored components) and
  optionally ``gradient(state, b, u, out)`` (∂ρ/∂u, for model-based learners);
- ``learner.kernel() -> LearnerKernel | None``: ``reset(state, b, trial, explore)``,
  ``act(state, b, obs, explore, u)`` and ``update(state, b, obs, u, r, obs_next, events,
  explore, diag)`` (writes the diagnostics ``(D,)``), with ``prepare(trials, steps, explore)``
  giving the state for a whole run (e.g. with its exploration noise drawn in advance).

``state`` is a plugin's own record (a namedtuple of arrays with the batch first, and numbers),
``b`` the row; every other argument is one row (1-d float64 arrays). A kernel reads and writes
row ``b`` alone, so running rows one after the other or all together changes nothing. A row
kernel allocates nothing (:func:`row_kernel`).

A plugin returns None from ``kernel()`` where a subclass overrides a batched method with other
code (:func:`unchanged`): that subclass then runs in the Python loop with its own code.
``REWARDLAB_FUSED=0`` in the environment switches the compiled loop off (the runner's ``fused``
argument overrides it); the results are the same either way.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import sys
import tempfile
import threading
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path
from types import FunctionType, ModuleType
from typing import Any

import numba
import numpy as np
from numba.core import types
from numba.core.compiler_lock import global_compiler_lock
from numba.core.dispatcher import Dispatcher
from numba.experimental.function_type import _get_wrapper_address

try:
    import fcntl
except ImportError:  # not POSIX: no compile lock (see _compiling)
    fcntl = None

ENV = "REWARDLAB_FUSED"


# --------------------------------------------------------------------------------------------
# Compiling kernels: numba's cache, kept honest across files
# --------------------------------------------------------------------------------------------

def _kernel_modules(globals_: dict[str, Any], own: str) -> set[str]:
    """The modules (other than ``own``) whose compiled functions a module with these globals
    can reach: those of the compiled functions and modules it names, transitively."""
    found: set[str] = set()
    todo: list[dict[str, Any]] = [globals_]
    seen: set[int] = set()
    while todo:
        g = todo.pop()
        if id(g) in seen:
            continue
        seen.add(id(g))
        for value in list(g.values()):
            if isinstance(value, Dispatcher):
                name = value.py_func.__module__
                g2 = value.py_func.__globals__
            elif isinstance(value, ModuleType) and any(
                    isinstance(v, Dispatcher) for v in vars(value).values()):
                name, g2 = value.__name__, vars(value)
            else:
                continue
            if name != own and name not in found:
                found.add(name)
                todo.append(g2)
    return found


def _files_digest(names: list[str]) -> str:
    """sha256 (16 hex digits) over the names and source files of these modules."""
    h = hashlib.sha256()
    for name in sorted(names):
        mod = sys.modules.get(name)
        path = getattr(mod, "__file__", None)
        h.update(name.encode())
        if path:
            h.update(Path(path).read_bytes())
    return h.hexdigest()[:16]


def _sources_digest(module: str, globals_: dict[str, Any]) -> str:
    """The digest of the source files of the other modules whose kernels ``module`` can call,
    or '' if there are none. numba renews a cached function when its own file changes, not
    when a function it calls from another file does (the caller keeps a copy of that code):
    this digest, in the cached name, makes such an edit a new cache entry."""
    names = sorted(_kernel_modules(globals_, module))
    return _files_digest(names) if names else ""


def jit(fn: Callable | None = None, *, nrt: bool = True, inline: bool = False,
        cache: bool = True) -> Any:
    """``numba.njit(cache=True)`` whose cache entry also names the sources of the kernels it
    calls from other files (:func:`_sources_digest`), so that editing any of them compiles it
    afresh instead of loading stale code. ``nrt=False`` compiles without numba's reference
    counting (for kernels that allocate nothing: see :func:`row_kernel`); ``inline=True``
    inlines it into its callers (numba's ``inline="always"``)."""
    def wrap(f: Callable) -> Any:
        digest = _sources_digest(f.__module__, f.__globals__)
        if digest:
            f.__qualname__ = f"{f.__qualname__}__{digest}"
        options: dict[str, Any] = {"cache": cache}
        if not nrt:
            options["_nrt"] = False
        if inline:
            options["inline"] = "always"
        return _locked(numba.njit(**options)(f))
    return wrap(fn) if fn is not None else wrap


def _locked(disp: Any) -> Any:
    """``disp`` whose compiles (and cache loads) hold :func:`_compiling`'s lock of its name.

    A compiled loop links the kernels it calls, and numba compiles each of them first as a
    function of its own; two processes compiling different loops that call the same kernels
    (a test's Python loop and a run's compiled one) would each compile those kernels. With
    the lock per kernel the second waits for the first and loads the kernel from numba's
    cache (``Dispatcher.compile`` looks there first). Locks are taken caller before callee,
    so two processes never wait for each other."""
    compile_ = disp.compile
    name = f"{disp.py_func.__module__}.{disp.py_func.__qualname__}"

    def compile(sig: Any) -> Any:
        # numba's own lock first: one thread of a process at a time holds file locks
        with global_compiler_lock, _compiling(name):
            return compile_(sig)

    disp.compile = compile
    return disp


def row_kernel(fn: Callable) -> Any:
    """:func:`jit` for a kernel that allocates nothing and returns no array (numba then refuses
    to compile one that does): it takes its arrays from its caller, which holds them for the
    call, so it is compiled without reference counting (numba's ``_nrt=False``), which a loop
    that calls kernels many times per step would otherwise pay at every call. Same operations,
    so the same bits."""
    return jit(fn, nrt=False)


def inline(fn: Callable) -> Any:
    """:func:`jit` inlined into its callers (small helpers of row kernels)."""
    return jit(fn, inline=True)


_plain: dict[Callable, Any] = {}


def compiled(fn: Any) -> Any:
    """``fn`` as a numba function: itself if it is one, else ``fn`` compiled (cached). A
    plugin's scalar formula may be plain Python (e.g. a reward's ``shape``)."""
    if isinstance(fn, Dispatcher):
        return fn
    found = _plain.get(fn)
    if found is None:
        found = _plain[fn] = jit(fn)
    return found


_composed: dict[tuple[Any, ...], Any] = {}


def compose(template: Callable, **bindings: Any) -> Any:
    """``template`` (a function or a numba function) with its global names ``bindings`` bound
    to these kernels: a new numba function, the same code, that numba compiles with the
    kernels in it as if they were written there (inlined, or linked). Its cached name carries
    the digest of the kernels' sources (their modules and what those call, transitively), so
    an edit of any of them compiles it afresh. The same template and kernels give the same
    function. A plain-function template is compiled as a row kernel (no reference counting:
    it allocates nothing); a numba one keeps its options."""
    key = (template, tuple(sorted((k, id(v)) for k, v in bindings.items())))
    found = _composed.get(key)
    if found is not None:
        return found
    options: dict[str, Any] = {"cache": True, "_nrt": False}
    if isinstance(template, Dispatcher):
        options = {"cache": True, **{k: v for k, v in template.targetoptions.items()
                                     if k in ("_nrt", "inline")}}
        template = template.py_func
    kernels_ = {k: compiled(v) for k, v in bindings.items()}
    modules: set[str] = set()
    names = []
    for name, kernel in sorted(kernels_.items()):
        f = kernel.py_func
        modules.add(f.__module__)
        modules |= _kernel_modules(f.__globals__, f.__module__)
        names.append(f"{name}={f.__module__}.{f.__qualname__}")
    digest = hashlib.sha256((";".join(names) + _files_digest(sorted(modules))).encode())
    g = dict(template.__globals__)
    g.update(kernels_)
    fn = FunctionType(template.__code__, g, template.__name__, template.__defaults__,
                      template.__closure__)
    fn.__qualname__ = f"{template.__qualname__}__{digest.hexdigest()[:16]}"
    fn.__module__ = template.__module__
    fn.__doc__ = template.__doc__
    found = _composed[key] = _locked(numba.njit(**options)(fn))
    return found


class Fn(types.WrapperAddressProtocol):
    """A scalar formula as a first-class value (``f(e) -> float``, :data:`SCALAR`), to be held
    in a kernel's state, e.g. the shape of a set-point reward: one compiled row kernel then
    serves every shape. It is called through its C wrapper (whose address is taken once),
    which cannot pass an exception on: numba reports it as "unraisable" and goes on, and
    :func:`guarded` turns such a report into an error of the whole call."""

    __slots__ = ("fn", "sig", "_address")

    def __init__(self, fn: Any, sig: Any) -> None:
        self.fn = compiled(fn)
        self.sig = sig
        self._address: int | None = None

    def __wrapper_address__(self) -> int:
        if self._address is None:
            self._address = _get_wrapper_address(self.fn, self.sig)
        return self._address

    def signature(self) -> Any:
        return self.sig

    def __reduce__(self) -> tuple[Any, tuple[Any, ...]]:
        return (Fn, (self.fn.py_func, self.sig))


SCALAR = types.float64(types.float64)
"""The signature of a scalar formula ``f(e) -> float`` held in a state (:class:`Fn`)."""


# --------------------------------------------------------------------------------------------
# What plugins describe
# --------------------------------------------------------------------------------------------

def typeof(value: Any) -> Any:
    return numba.typeof(value)


class _Record:
    """Common to the kernel records: the state's numba type (computed once) and the compiled
    entry points of the calls made with this record (:func:`call`)."""

    state: tuple

    def __post_init__(self) -> None:
        object.__setattr__(self, "state_type", typeof(self.state))
        object.__setattr__(self, "entries", {})


@dataclass(frozen=True, eq=False)
class PlantKernel(_Record):
    """A plant's row kernels and state; ``events`` names the entries ``step`` writes,
    ``observation_size`` the length of what ``observe`` writes."""

    state: tuple
    step: Any
    observe: Any = None
    events: tuple[str, ...] = ()
    observation_size: int = 0


@dataclass(frozen=True, eq=False)
class RewardKernel(_Record):
    """A reward's row kernel and state. ``row`` writes ``parts`` entries; the first
    ``len(components)`` of them are the reward's stored components, by these names.
    ``events`` names the plant's events the row reads, in the order it reads them (the
    plant's kernel must report them first, in that order)."""

    state: tuple
    row: Any
    parts: int = 0
    components: tuple[str, ...] = ()
    gradient: Any = None
    events: tuple[str, ...] = ()


@dataclass(frozen=True, eq=False)
class LearnerKernel(_Record):
    """A learner's row kernels and state; ``diagnostics`` names the entries ``update``
    writes. ``prepare(trials, steps, explore)`` returns the kernel to run a whole compiled
    run with (e.g. with the exploration noise of every trial drawn in advance; default:
    this one)."""

    state: tuple
    reset: Any
    act: Any
    update: Any
    diagnostics: tuple[str, ...] = ()
    prepare: Callable[[int, int, np.ndarray], LearnerKernel] | None = None

    def for_run(self, trials: int, steps: int, explore: np.ndarray) -> LearnerKernel:
        return self.prepare(trials, steps, explore) if self.prepare else self

    def with_state(self, state: tuple) -> LearnerKernel:
        """The same kernels on another state of the same numba type (e.g. other noise
        arrays): its type and entry points are reused."""
        out = object.__new__(LearnerKernel)
        out.__dict__.update(self.__dict__)
        object.__setattr__(out, "state", state)
        object.__setattr__(out, "prepare", None)
        return out


def enabled(fused: bool | None) -> bool:
    """Whether the runner may take the compiled loop: ``fused`` if given, else the
    environment."""
    if fused is not None:
        return fused
    return os.environ.get(ENV, "1").strip().lower() not in ("0", "false", "no", "off")


def unchanged(obj: Any, base: type, *names: str) -> bool:
    """True if ``type(obj)`` inherits the methods ``names`` from ``base`` unchanged.

    A subclass that overrides one of them computes something else, so the kernels that
    ``base``'s methods run must not stand for it."""
    cls = type(obj)
    return isinstance(obj, base) and all(getattr(cls, n) is getattr(base, n) for n in names)


# --------------------------------------------------------------------------------------------
# Calling compiled loops without numba's per-call typing
# --------------------------------------------------------------------------------------------

_entries: dict[tuple[Any, ...], Callable] = {}

COMPILE_LOCKS = Path(tempfile.gettempdir()) / "rewardlab-compile-locks"
_held = threading.local()   # .names: the locks this thread holds (a nested compile's own)


@contextlib.contextmanager
def _compiling(name: str) -> Iterator[None]:
    """Hold a machine-wide lock named after one compiled entry point and numba's cache folder
    while it is compiled or loaded. Processes that need the same loop at the same time (a
    run's pool workers on a cold cache, parallel test workers) would each compile it; with the
    lock, the first compiles and writes numba's cache, and the others wait and load it from
    there. Processes with different cache folders cannot share a compile, so they do not wait
    for each other. Without POSIX file locks (or a writable temporary folder) every process
    compiles on its own, as numba does."""
    held = _held.__dict__.setdefault("names", set())
    if fcntl is None or name in held:
        yield   # no POSIX locks, or this thread holds it already (a nested compile)
        return
    try:
        COMPILE_LOCKS.mkdir(exist_ok=True)
        where = f"{numba.config.CACHE_DIR}\0{name}".encode()
        fd = os.open(COMPILE_LOCKS / f"{hashlib.sha256(where).hexdigest()[:24]}.lock",
                     os.O_RDWR | os.O_CREAT, 0o666)
    except OSError:
        yield
        return
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        held.add(name)
        yield
    finally:
        held.discard(name)
        os.close(fd)    # closing drops the lock; the file stays for the next compiler


def entry(fn: Any, arg_types: tuple[Any, ...]) -> Callable:
    """The compiled (and cached) entry point of the numba function ``fn`` for exactly
    ``arg_types``.

    Calling it skips numba's typing of the arguments (for a kernel's state, a tuple of many
    arrays, that costs more than a step of the batch): the caller guarantees the types, which
    :func:`call` and :mod:`bench.run.compiled` take from the arguments of the first call."""
    key = (fn, arg_types)
    found = _entries.get(key)
    if found is None:
        options = {k: v for k, v in fn.targetoptions.items() if k == "_nrt"}
        f = fn.py_func
        with _compiling(f"{f.__module__}.{f.__qualname__}{arg_types}"):
            disp = numba.njit(types.none(*arg_types), cache=True, **options)(f)
        found = _entries[key] = disp.overloads[arg_types].entry_point
    return found


class KernelRaised(RuntimeError):
    """A scalar formula held in a state (:class:`Fn`) raised inside a compiled call (its
    exception could not pass its C wrapper; numba reported it as unraisable)."""


def guarded(fn: Callable, *args: Any) -> None:
    """``fn(*args)``, raising :class:`KernelRaised` if a formula reached through its address
    raised meanwhile."""
    caught: list[Any] = []
    previous = sys.unraisablehook
    sys.unraisablehook = caught.append
    try:
        fn(*args)
    finally:
        sys.unraisablehook = previous
    if caught:
        exc = caught[0].exc_value
        raise KernelRaised(f"a plugin's formula raised {type(exc).__name__}: {exc} (a formula "
                           f"held in a kernel's state reports trouble as NaN instead)")


def call(record: _Record, template: Callable, args: tuple[Any, ...], **bindings: Any) -> None:
    """``template`` composed with ``bindings`` (:func:`compose`), called with ``args``; its
    entry point is kept in ``record`` (the argument types are those of the first call:
    callers pass C-contiguous, writable arrays of fixed rank)."""
    key = (template, tuple(sorted((k, id(v)) for k, v in bindings.items())))
    found = record.entries.get(key)
    if found is None:
        types_ = tuple(record.state_type if a is record.state else typeof(a) for a in args)
        found = record.entries[key] = entry(compose(template, **bindings), types_)
    guarded(found, *args)


def _rows(a: Any, ndim: int, what: str) -> np.ndarray:
    """``a`` as a C-contiguous, writable float64 array of rank ``ndim`` (a copy if needed)."""
    out = np.require(a, dtype=np.float64, requirements=("C", "W"))
    if out.ndim != ndim:
        from bench.errors import ContractError
        raise ContractError(f"{what} has shape {out.shape}, expected {ndim} axes",
                            "keep the batch axis first")
    return out


# --------------------------------------------------------------------------------------------
# The batched calls: every row of a batch through a plugin's row kernel
# --------------------------------------------------------------------------------------------

def _step_loop(state, x, u, x_next, events):  # pragma: no cover - jit
    for b in range(x.shape[0]):
        step(state, b, x[b], u[b], x_next[b], events[b])  # noqa: F821 - bound by compose


def step_rows(k: PlantKernel, x: np.ndarray, u: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(x_next (B, n), events (B, E)) of ``k.step`` on every row."""
    x, u = _rows(x, 2, "x"), _rows(u, 2, "u")
    x_next = np.empty_like(x)
    events = np.zeros((x.shape[0], len(k.events)))
    call(k, _step_loop, (k.state, x, u, x_next, events), step=k.step)
    return x_next, events


def _observe_loop(state, x, obs):  # pragma: no cover - jit
    for b in range(x.shape[0]):
        observe(state, b, x[b], obs[b])  # noqa: F821 - bound by compose


def observe_rows(k: PlantKernel, x: np.ndarray) -> np.ndarray:
    """``k.observe`` of every row, (B, observation_size)."""
    x = _rows(x, 2, "x")
    obs = np.empty((x.shape[0], k.observation_size))
    call(k, _observe_loop, (k.state, x, obs), observe=k.observe)
    return obs


def _reward_loop(state, x, u, x_next, events, r, parts):  # pragma: no cover - jit
    for b in range(x.shape[0]):
        r[b] = reward(state, b, x[b], u[b], x_next[b], events[b],  # noqa: F821
                      parts[b])


def reward_rows(k: RewardKernel, x: np.ndarray, u: np.ndarray, x_next: np.ndarray,
                events: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """(r (B,), parts (B, P)) of ``k.row`` on every row; ``events`` (B, E)."""
    x, u, x_next = _rows(x, 2, "x"), _rows(u, 2, "u"), _rows(x_next, 2, "x_next")
    events = _rows(events, 2, "events")
    r = np.empty(x.shape[0])
    parts = np.zeros((x.shape[0], max(k.parts, 1)))
    call(k, _reward_loop, (k.state, x, u, x_next, events, r, parts), reward=k.row)
    return r, parts[:, :k.parts]


def _gradient_loop(state, u, out):  # pragma: no cover - jit
    for b in range(u.shape[0]):
        gradient(state, b, u[b], out[b])  # noqa: F821 - bound by compose


def gradient_rows(k: RewardKernel, u: np.ndarray) -> np.ndarray:
    """∂ρ/∂u of every row, ``k.gradient`` (B, m)."""
    u = _rows(u, 2, "u")
    out = np.zeros_like(u)
    call(k, _gradient_loop, (k.state, u, out), gradient=k.gradient)
    return out


def _reset_loop(state, rows, trial, explore):  # pragma: no cover - jit
    for b in range(rows):
        reset(state, b, trial, explore)  # noqa: F821 - bound by compose


def reset_rows(k: LearnerKernel, rows: int, trial: int, explore: bool) -> None:
    """``k.reset`` of every row."""
    call(k, _reset_loop, (k.state, int(rows), int(trial), bool(explore)), reset=k.reset)


def _act_loop(state, obs, explore, u):  # pragma: no cover - jit
    for b in range(obs.shape[0]):
        act(state, b, obs[b], explore, u[b])  # noqa: F821 - bound by compose


def act_rows(k: LearnerKernel, obs: np.ndarray, explore: bool, actions: int) -> np.ndarray:
    """``k.act`` of every row, (B, actions)."""
    obs = _rows(obs, 2, "x")
    u = np.empty((obs.shape[0], actions))
    call(k, _act_loop, (k.state, obs, bool(explore), u), act=k.act)
    return u


def _update_loop(state, obs, u, r, obs_next, events, explore, active,
                 diag):  # pragma: no cover - jit
    for b in range(obs.shape[0]):
        if active[b]:
            update(state, b, obs[b], u[b], r[b], obs_next[b],  # noqa: F821 - bound by compose
                   events[b], explore, diag[b])


def update_rows(k: LearnerKernel, obs: np.ndarray, u: np.ndarray, r: np.ndarray,
                obs_next: np.ndarray, events: np.ndarray | None, explore: bool,
                active: np.ndarray | None) -> np.ndarray:
    """``k.update`` of every active row; the diagnostics (B, D), 0 on inactive rows."""
    obs, u, obs_next = _rows(obs, 2, "x"), _rows(u, 2, "u"), _rows(obs_next, 2, "x_next")
    B = obs.shape[0]
    r = _rows(r, 1, "reward")
    events = np.zeros((B, 0)) if events is None else _rows(events, 2, "events")
    active = np.ones(B, dtype=np.bool_) if active is None else \
        np.require(active, dtype=np.bool_, requirements=("C", "W"))
    diag = np.zeros((B, max(len(k.diagnostics), 1)))
    call(k, _update_loop, (k.state, obs, u, r, obs_next, events, bool(explore), active, diag),
         update=k.update)
    return diag[:, :len(k.diagnostics)]


def events_array(events: dict[str, np.ndarray] | None, names: tuple[str, ...],
                 rows: int) -> np.ndarray:
    """The (B, E) array of a step's events in the order of ``names`` (missing: 0)."""
    out = np.zeros((rows, len(names)))
    for i, name in enumerate(names):
        if events and name in events:
            out[:, i] = events[name]
    return out
