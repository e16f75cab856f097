"""Profile Warp CPU kernels with Linux ``perf``: symbols and per-instruction counts for JIT code.

Warp links its CPU modules in memory (LLVM JIT), so ``perf`` sees anonymous addresses. This
module writes ``/tmp/perf-<pid>.map`` (perf's JIT symbol map) from each loaded module's object
file (``nm``/``objdump -t`` of the cached ``.o``), placing every function of the object by its
offset from a kernel entry point whose address Warp knows. Then ``perf report`` names the
functions, and :func:`annotate` prints the hottest instructions with ``objdump``'s disassembly.

    perf record -e cpu-clock -F 2000 -o perf.data python benchmarks/perfmap.py run SCRIPT [ARGS]
    perf report -i perf.data --no-children --sort symbol
    perf script -i perf.data -F ip,sym > samples.txt
    python benchmarks/perfmap.py annotate samples.txt [--top 40] [--lines]

``run`` executes SCRIPT (as ``__main__``) and writes the map for every module it loaded when it
exits; ``run --lines`` also compiles the modules with line tables
(``-debug-info-kind=line-tables-only``, a separate kernel-cache entry), so that ``annotate
--lines`` can charge the samples to the *Python* source lines of the kernels (through the
``<L n>`` comments Warp writes into the generated C++; the innermost inlined line wins). Needs
``perf`` and binutils (``objdump``, ``addr2line``); CPU modules only.
"""

from __future__ import annotations

import argparse
import collections
import ctypes
import json
import os
import runpy
import subprocess
import sys

MAP_INDEX = "/tmp/wpt-perfmap-{pid}.json"  # object files and load addresses, for annotate


def _text_symbols(obj: str) -> dict[str, tuple[str, int, int]]:
    """name -> (section, offset, size) of the object's function symbols."""
    out = subprocess.run(["objdump", "-t", "-C", obj], capture_output=True, text=True, check=True).stdout
    syms = {}
    for line in out.splitlines():
        if "\t" not in line:
            continue
        left, right = line.split("\t", 1)
        fields = left.split()
        if len(fields) < 3 or "F" not in fields[1:-1]:
            continue
        size_s, name = right.split(None, 1) if " " in right.strip() else (right.strip(), "")
        syms[name.strip()] = (fields[-1], int(fields[0], 16), int(size_s, 16))
    return syms


def write_perf_map(pid: int | None = None) -> str:
    """Write perf's map for every CPU module Warp has loaded in this process; returns its path."""
    import warp as wp  # noqa: F401

    try:
        from warp._src import context  # Warp's loaded modules are known only to its private runtime
    except ImportError:
        raise RuntimeError("perfmap needs Warp's private module warp._src.context, which this Warp "
                           "version does not have") from None

    pid = pid or os.getpid()
    lines, index = [], []
    for module in list(context.runtime.module_registry.values() if hasattr(context.runtime, "module_registry") else []) or _modules():
        for (dev, _bd), ex in list(getattr(module, "execs", {}).items()):
            if dev is not None or not getattr(ex, "binary_path", None) or not os.path.exists(ex.binary_path):
                continue
            syms = _text_symbols(ex.binary_path)
            base = {}
            for kernel in module.kernels.values() if isinstance(module.kernels, dict) else module.kernels:
                try:
                    hooks = ex.get_kernel_hooks(kernel)
                    name = ex.get_kernel_mangled_name(kernel) + "_cpu_forward"
                except Exception:
                    continue
                addr = ctypes.cast(hooks.forward, ctypes.c_void_p).value
                if addr and name in syms:
                    sec, off, _ = syms[name]
                    base[sec] = addr - off
            for name, (sec, off, size) in syms.items():
                if sec in base and size:
                    lines.append(f"{base[sec] + off:x} {size:x} {name}")
            if base:
                index.append({"obj": ex.binary_path, "base": base})
    path = f"/tmp/perf-{pid}.map"
    with open(path, "w") as f:
        f.write("\n".join(lines) + "\n")
    with open(MAP_INDEX.format(pid=pid), "w") as f:
        json.dump(index, f)
    return path


def _modules():
    import gc

    try:
        from warp._src.context import Module
    except ImportError:
        return []  # no private Module class: only the runtime's registry (write_perf_map) is used

    return [o for o in gc.get_objects() if isinstance(o, Module)]


LINE_FLAGS = "-march=native -debug-info-kind=line-tables-only -dwarf-version=5"


def _python_lines(obj: str, sec: str, offsets: list[int]) -> dict[int, str]:
    """offset -> the Python source line (from the generated C++'s ``<L n>`` comments) that the
    instruction at ``offset`` of section ``sec`` belongs to."""
    out = subprocess.run(["addr2line", "-a", "-i", "-e", obj, "-j", sec] + [f"{o:x}" for o in offsets],
                         capture_output=True, text=True).stdout.splitlines()
    # groups: an address line, then its frames innermost first; keep the innermost frame in
    # the generated C++ (frames in Warp's headers are its builtins)
    cpp = os.path.join(os.path.dirname(obj), os.path.basename(obj).split(".cpu")[0] + ".cpp")
    src = open(cpp).read().splitlines() if os.path.exists(cpp) else []
    frames: dict[int, int] = {}
    cur = None
    for line in out:
        if line.startswith("0x"):
            cur = int(line, 16)
            continue
        path, _, num = line.rpartition(":")
        if cur is not None and cur not in frames and path.endswith(os.path.basename(cpp)):
            try:
                frames[cur] = int(num.split()[0])
            except ValueError:
                pass
    res = {}
    for off in offsets:
        n = frames.get(off, 0) - 1
        label, func = None, "?"
        for i in range(min(n, len(src) - 1), -1, -1):
            t = src[i].strip()
            if label is None and t.startswith("//") and "<L " in t:
                label = " ".join(t[2:].split())
            if (t.startswith("static ") or t.startswith("WP_API ")) and "(" in t:
                func = t.split("(")[0].split()[-1]
                break
        res[off] = f"{func}: {label or '?'}"
    return res


def annotate(samples: str, top: int = 40, lines: bool = False) -> None:
    """Hottest instructions (or, with ``lines``, Python source lines) of the JIT code in
    ``perf script -F ip,sym`` output."""
    ips = collections.Counter()
    total = 0
    for line in open(samples):
        parts = line.split()
        if parts:
            try:
                ips[int(parts[0], 16)] += 1
                total += 1
            except ValueError:
                pass
    idx = []
    for p in os.listdir("/tmp"):
        if p.startswith("wpt-perfmap-"):
            idx += json.load(open(os.path.join("/tmp", p)))
    for entry in idx:
        obj = entry["obj"]
        dis = subprocess.run(["objdump", "-d", "-C", "--no-show-raw-insn", obj], capture_output=True, text=True).stdout
        sec_lines = {}
        cur = None
        for line in dis.splitlines():
            if line.startswith("Disassembly of section "):
                cur = line.split()[-1].rstrip(":")
                sec_lines[cur] = {}
            elif cur and ":" in line and line.strip() and line.strip()[0] in "0123456789abcdef":
                a, _, ins = line.strip().partition(":")
                try:
                    sec_lines[cur][int(a, 16)] = ins.strip()
                except ValueError:
                    pass
        rows = []
        for sec, b in entry["base"].items():
            for off, ins in sec_lines.get(sec, {}).items():
                c = ips.get(b + off, 0)
                if c:
                    rows.append((c, sec, off, ins))
        rows.sort(reverse=True)
        print(f"{obj}: {sum(r[0] for r in rows)} of {total} samples")
        if lines:
            by = collections.Counter()
            for sec in entry["base"]:
                offs = [r[2] for r in rows if r[1] == sec]
                lab = _python_lines(obj, sec, offs)
                for c, s2, off, _ in rows:
                    if s2 == sec:
                        by[lab.get(off, "?")] += c
            for label, c in by.most_common(top):
                print(f"{100 * c / total:6.2f}%  {label[:150]}")
            continue
        for c, sec, off, ins in rows[:top]:
            print(f"{100 * c / total:6.2f}%  {sec}+{off:06x}  {ins}")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    r = sub.add_parser("run", help="run a script, then write the perf map of its Warp modules")
    r.add_argument("--lines", action="store_true", help="compile Warp modules with line tables")
    r.add_argument("script")
    r.add_argument("args", nargs=argparse.REMAINDER)
    a = sub.add_parser("annotate", help="hottest JIT instructions from `perf script -F ip,sym` output")
    a.add_argument("samples")
    a.add_argument("--top", type=int, default=40)
    a.add_argument("--lines", action="store_true", help="charge samples to Python source lines")
    args = ap.parse_args()
    if args.cmd == "run":
        if args.lines:
            import warp as wp

            wp.config.cpu_compiler_flags = LINE_FLAGS
        sys.argv = [args.script] + args.args
        sys.path.insert(0, os.path.dirname(os.path.abspath(args.script)))
        try:
            runpy.run_path(args.script, run_name="__main__")
        finally:
            print("perf map:", write_perf_map(), file=sys.stderr)
    else:
        annotate(args.samples, args.top, args.lines)


if __name__ == "__main__":
    main()
