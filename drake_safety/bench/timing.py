"""Timing the Drake callbacks of the diagram's Python systems per tick: ``_TickTimer``,
and the monkey-patching of the ``Declare*`` methods while the diagram is built
(``_timed_declarations``), restored at once."""

from __future__ import annotations

import collections
import contextlib
import time

_CALLBACK_DECLARATIONS = (
    "DeclareVectorOutputPort", "DeclareAbstractOutputPort",
    "DeclarePeriodicDiscreteUpdateEvent", "DeclarePeriodicUnrestrictedUpdateEvent",
    "DeclarePeriodicPublishEvent", "DeclarePerStepDiscreteUpdateEvent",
    "DeclarePerStepUnrestrictedUpdateEvent", "DeclarePerStepPublishEvent",
)



class _TickTimer:
    """Exclusive time per (subsystem name, tick) of wrapped Drake callbacks: wall
    (perf_counter) and this thread's CPU time (thread_time: not charged for preemption by other
    processes on a shared machine)."""

    def __init__(self, period: float):
        self.period = float(period)
        self.active = False
        self.time = collections.defaultdict(lambda: collections.defaultdict(float))
        self.cpu = collections.defaultdict(lambda: collections.defaultdict(float))
        self.calls = collections.defaultdict(lambda: collections.defaultdict(int))
        self.evals = collections.defaultdict(lambda: collections.defaultdict(int))
        self.eval_time = collections.defaultdict(lambda: collections.defaultdict(float))
        self._stack: list[list[float]] = []  # [child wall, child cpu] per frame
        self._tick = None

    def timed(self, system, fn):
        """``fn`` (a callback of ``system`` taking a Context first) timed while active."""
        if getattr(fn, "_bench_timed", False):
            return fn
        timer = self

        def wrapper(*args, **kwargs):
            if not timer.active or not args:
                return fn(*args, **kwargs)
            get_time = getattr(args[0], "get_time", None)
            if get_time is None:
                return fn(*args, **kwargs)
            tick = int(round(get_time() / timer.period))
            stack = timer._stack
            outer = timer._tick
            timer._tick = tick
            stack.append([0.0, 0.0])
            c0 = time.thread_time()
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                elapsed = time.perf_counter() - t0
                cpu = time.thread_time() - c0
                child, child_cpu = stack.pop()
                if stack:
                    stack[-1][0] += elapsed
                    stack[-1][1] += cpu
                timer._tick = outer
                name = system.get_name()
                timer.time[name][tick] += elapsed - child
                timer.cpu[name][tick] += cpu - child_cpu
                timer.calls[name][tick] += 1

        wrapper._bench_timed = True
        return wrapper

    def count_evaluations(self, name: str, obj) -> bool:
        """Wraps ``obj.evaluate`` (instance attribute) to count calls per tick; False if not
        possible."""
        fn = getattr(obj, "evaluate", None)
        if fn is None or getattr(fn, "_bench_timed", False):
            return False
        timer = self

        def evaluate(*args, **kwargs):
            tick = timer._tick
            if not timer.active or tick is None:
                return fn(*args, **kwargs)
            t0 = time.perf_counter()
            try:
                return fn(*args, **kwargs)
            finally:
                timer.eval_time[name][tick] += time.perf_counter() - t0
                timer.evals[name][tick] += 1

        evaluate._bench_timed = True
        try:
            obj.evaluate = evaluate
        except (AttributeError, TypeError):
            return False
        return True


def _is_callback(x) -> bool:
    return callable(x) and not isinstance(x, type)


def _declaring(original, timer: _TickTimer):
    def declare(self, *args, **kwargs):
        args = [timer.timed(self, a) if _is_callback(a) else a for a in args]
        kwargs = {k: timer.timed(self, v) if _is_callback(v) else v for k, v in kwargs.items()}
        return original(self, *args, **kwargs)
    return declare


@contextlib.contextmanager
def _timed_declarations(classes, timer: _TickTimer):
    """While open, systems of ``classes`` constructed get their Drake callbacks wrapped by
    ``timer``; the classes are restored on exit."""
    saved = []
    try:
        for cls in classes:
            for name in _CALLBACK_DECLARATIONS:
                original = getattr(cls, name, None)
                if original is None:
                    continue
                saved.append((cls, name, name in cls.__dict__, cls.__dict__.get(name)))
                setattr(cls, name, _declaring(original, timer))
        yield
    finally:
        for cls, name, had_own, value in reversed(saved):
            if had_own:
                setattr(cls, name, value)
            else:
                delattr(cls, name)


def _leaf_systems(diagram) -> list:
    """Every leaf system of a diagram, through its nested diagrams (station, controller)."""
    from pydrake.systems.framework import Diagram

    leaves = []
    for system in diagram.GetSystems():
        leaves += _leaf_systems(system) if isinstance(system, Diagram) else [system]
    return leaves


def _python_system_classes(diagram) -> list[type]:
    """The Python-defined LeafSystem classes of a diagram (not pydrake's own)."""
    from pydrake.systems.framework import LeafSystem

    classes = []
    for system in _leaf_systems(diagram):
        cls = type(system)
        if (isinstance(system, LeafSystem) and not cls.__module__.startswith("pydrake")
                and cls not in classes):
            classes.append(cls)
    return classes


def _evaluation_objects(system) -> list:
    """Attributes of a system with an ``evaluate`` method (its DangerEvaluation(s))."""
    found = []
    for value in getattr(system, "__dict__", {}).values():
        if not isinstance(value, type) and callable(getattr(value, "evaluate", None)) \
                and all(value is not f for f in found):
            found.append(value)
    return found
