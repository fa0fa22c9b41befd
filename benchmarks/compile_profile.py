"""Where a first run's compile time goes: numba's compile time per function, exclusive of the
functions it compiles inside (a stack of compiles, passes and LLVM phases; the time goes to the
innermost), split into numba's front end (bytecode to IR and its rewrites, typing, IR inlining,
lowering to LLVM IR, the wrappers) and LLVM (parsing the IR text, the per-function and per-module
optimizations, machine code) and the cache.

    python benchmarks/compile_profile.py [--top 30] [--json OUT] -- GINS ARGS...
    python benchmarks/compile_profile.py -- process ALIGNED -p calibration/estimated.toml -o OUT

Runs ``gins ARGS`` in this process with an empty numba cache of its own (a temporary
``NUMBA_CACHE_DIR``, so that everything compiles) and prints CPU seconds (``time.process_time``)
per category and per function, with the number of compiles (overloads of numpy's functions count
once per signature and per caller's options). The timers patch numba internals (0.68): a
measurement tool, not a test.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import sys
import tempfile
import time


def _category(phase: str) -> str:
    if phase.startswith(("llvm:", "cache", "wrapper")):
        return phase
    return {"nopython_type_inference": "typing", "native_lowering": "lowering", "inline_inlinables": "inline",
            "python": "python"}.get(phase, "front end")


class Profiler:
    """Exclusive CPU time per (function, phase): a stack of frames, the time between two events
    going to the innermost."""

    def __init__(self) -> None:
        self.excl: dict = collections.defaultdict(float)
        self.compiles: collections.Counter = collections.Counter()
        self.stack = [["(outside numba)", "python", time.process_time()]]

    def push(self, fn: str, phase: str) -> None:
        now = time.process_time()
        top = self.stack[-1]
        self.excl[top[0], top[1]] += now - top[2]
        self.stack.append([fn, phase, now])

    def pop(self) -> None:
        now = time.process_time()
        top = self.stack.pop()
        self.excl[top[0], top[1]] += now - top[2]
        self.stack[-1][2] = now

    def install(self) -> None:
        from numba.core import caching, codegen, cpu, event

        prof = self

        class Compile(event.Listener):
            def on_start(self, ev):
                f = ev.data["dispatcher"].py_func
                name = f"{f.__module__}.{f.__qualname__}"
                prof.compiles[name] += 1
                prof.push(name, "front end")

            def on_end(self, ev):
                prof.pop()

        class Pass(event.Listener):
            def on_start(self, ev):
                prof.push(prof.stack[-1][0], ev.data["name"].split(" [")[0])

            def on_end(self, ev):
                prof.pop()

        event.register("numba:compile", Compile())
        event.register("numba:run_pass", Pass())

        def timed(cls, meth: str, phase: str) -> None:
            orig = getattr(cls, meth)

            def wrapper(*a, **k):
                prof.push(prof.stack[-1][0], phase)
                try:
                    return orig(*a, **k)
                finally:
                    prof.pop()

            setattr(cls, meth, wrapper)

        timed(codegen.CPUCodeLibrary, "add_ir_module", "llvm:parse")
        timed(codegen.CPUCodeLibrary, "_optimize_functions", "llvm:function passes")
        timed(codegen.CPUCodeLibrary, "finalize", "llvm:link")
        timed(codegen.CPUCodeLibrary, "_optimize_final_module", "llvm:module passes")
        timed(codegen.CPUCodeLibrary, "_finalize_final_module", "llvm:machine code")
        timed(codegen.JITCodeLibrary, "_finalize_specific", "llvm:machine code")
        timed(codegen.CPUCodeLibrary, "serialize_using_object_code", "cache")
        timed(cpu.CPUContext, "create_cpython_wrapper", "wrapper")
        timed(cpu.CPUContext, "create_cfunc_wrapper", "wrapper")
        timed(caching.Cache, "save_overload", "cache")
        timed(caching.Cache, "load_overload", "cache")

    def report(self, top: int) -> dict:
        now = time.process_time()
        self.excl[self.stack[0][0], self.stack[0][1]] += now - self.stack[0][2]
        self.stack[0][2] = now
        by_fn: dict = collections.defaultdict(lambda: collections.defaultdict(float))
        by_cat: dict = collections.defaultdict(float)
        for (fn, phase), s in self.excl.items():
            c = _category(phase)
            by_fn[fn][c] += s
            by_cat[c] += s
        cats = sorted(by_cat, key=lambda c: -by_cat[c])
        print(f"CPU {sum(by_cat.values()):.2f} s; functions compiled {len(self.compiles)}, "
              f"compiles {sum(self.compiles.values())}", file=sys.stderr)
        for c in cats:
            print(f"  {c:22s} {by_cat[c]:7.2f} s", file=sys.stderr)
        print(f"{'function':56s} {'n':>3s} {'excl':>6s} " + " ".join(f"{c[:10]:>10s}" for c in cats), file=sys.stderr)
        for fn, cs in sorted(by_fn.items(), key=lambda kv: -sum(kv[1].values()))[:top]:
            name = fn.replace("numba.np.arrayobj.", "np:").replace(".<locals>.impl", "")[-56:]
            print(f"{name:56s} {self.compiles.get(fn, 0):3d} {sum(cs.values()):6.2f} "
                  + " ".join(f"{cs.get(c, 0.0):10.2f}" for c in cats), file=sys.stderr)
        return {"categories": dict(by_cat), "functions": {k: dict(v) for k, v in by_fn.items()},
                "compiles": dict(self.compiles)}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--top", type=int, default=30)
    ap.add_argument("--json", help="write the figures to this file")
    ap.add_argument("gins_args", nargs=argparse.REMAINDER)
    args = ap.parse_args()
    gins_args = args.gins_args[1:] if args.gins_args[:1] == ["--"] else args.gins_args
    if not gins_args:
        ap.error("the gins command to profile, after --")
    with tempfile.TemporaryDirectory() as cache:
        os.environ["NUMBA_CACHE_DIR"] = cache
        prof = Profiler()
        prof.install()
        from gins.cli.main import cli

        try:
            cli.main(args=["-q", *gins_args], prog_name="gins", standalone_mode=False)
        finally:
            res = prof.report(args.top)
            if args.json:
                with open(args.json, "w") as f:
                    json.dump(res, f, indent=1)


if __name__ == "__main__":
    main()
