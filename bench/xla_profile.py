"""Per-op time of a jax.profiler CPU trace, grouped by HLO op kind and by source line.

    python bench/xla_profile.py TRACE_DIR [--hlo DUMP_DIR] [--top 25] [--json OUT]
    python bench/xla_profile.py --flops DUMP_DIR     # dot FLOPs of one update

Reads the newest *.xplane.pb under TRACE_DIR (jax 0.10 writes one event per executed
thunk; jax 0.4.13 only with XLA_FLAGS=--xla_cpu_enable_xprof_traceme=true, and its
trace of one full-size DreamerV3 train step outgrew 24 GB of memory) and sums
each event's exclusive time (its duration less that of the events nested in it on the
same thread). With --hlo (an --xla_dump_to folder with --xla_dump_hlo_as_text), each
op is also attributed to the source line in its metadata, and fusions to the kind of
their root instruction.
"""

from __future__ import annotations

import collections
import dataclasses
import glob
import json
import os
import re
import sys

# `python bench/xla_profile.py`: the repository first (bench/envs.py is not envs).
sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from bench.common import parse_options, refuse  # noqa: E402
from mjx_dreamer.config.options import opt  # noqa: E402

SKIP = ("$", "ThunkExecutor", "PjitFunction", "TfrtCpuExecutable", "ThreadpoolListener")
SKIP += ("CommonPjRt", "end: ", "PjRt", "Execute")


def exclusive(path: str) -> collections.Counter:
    """op name -> exclusive ns, summed over the host threads."""
    from jax.profiler import ProfileData

    total = collections.Counter()
    for plane in ProfileData.from_file(path).planes:
        if plane.name != "/host:CPU":
            continue
        for line in plane.lines:
            evs = sorted(
                ((e.start_ns, e.duration_ns, e.name) for e in line.events),
                key=lambda e: (e[0], -e[1]),
            )
            stack: list[list] = []  # [end, name, duration, child ns]
            for start, dur, name in [*evs, (float("inf"), 0.0, "")]:
                while stack and stack[-1][0] <= start:
                    _, n, d, child = stack.pop()
                    total[n] += max(0.0, d - child)
                    if stack:
                        stack[-1][3] += d
                stack.append([start + dur, name, dur, 0.0])
    return total


def hlo_index(dump: str) -> dict[str, tuple[str, str, float]]:
    """instruction -> (kind, where, FLOPs) from the largest after-opt HLO text.

    kind is the op, or fusion(<root op>); where is the source line or op_name of the
    instruction (of its first dot or convolution for fusions holding one); FLOPs are
    those of every dot and convolution inside (fusions included), as module_flops
    counts them, per execution of the instruction.
    """
    files = glob.glob(os.path.join(dump, "*after_optimizations.txt"))
    if not files:
        return {}
    text = open(max(files, key=os.path.getsize)).read()  # the update
    inst = re.compile(r"\s*(ROOT )?%?([\w.\-]+) = (\w+)\[([\d,]*)\]\S* ([\w\-]+)\((.*)")
    shapes, comps, owner = {}, collections.defaultdict(list), {}
    comp = None
    for line in text.splitlines():
        head = re.match(r"^(?:ENTRY )?%?([\w.\-]+) [^=]*\{$", _uncomment(line))
        if head:
            comp = head.group(1)
            continue
        m = inst.match(line)
        if not m:
            continue
        root, name, _, dims, op, rest = m.groups()
        shape = [int(d) for d in dims.split(",") if d]
        shapes[name] = shape
        opn = re.search(r'op_name="([^"]+)"', rest)
        src = re.search(r'source_file="([^"]+)" source_line=(\d+)', rest)
        where = (
            f"{os.path.basename(src.group(1))}:{src.group(2)}"
            if src
            else (opn.group(1) if opn else "?")
        )
        calls = re.search(r"calls=%?([\w.\-]+)", rest)
        flops = _op_flops(op, rest, shapes, shape)
        comps[comp].append((name, op, where, calls.group(1) if calls else None, flops))
        owner[name] = (root is not None, comp)

    def info(c: str, seen: frozenset = frozenset()) -> tuple[str, str, float]:
        root_op, first_dot, total, any_where = "?", "", 0.0, "?"
        seen = seen | {c}
        for name, op, where, sub, flops in comps.get(c, []):
            if owner[name][0]:
                root_op = op
            if any_where == "?" or ("Dense" in where and "Dense" not in any_where):
                any_where = where
            if sub and sub not in seen:
                _, w, f = info(sub, seen)
                total += f
                first_dot = first_dot or (w if f else "")
            if op in ("dot", "convolution"):
                total += flops
                first_dot = first_dot or (where if where != "?" else "")
        return root_op, first_dot or any_where, total

    out = {}
    for items in comps.values():
        for name, op, where, sub, flops in items:
            if sub and op == "fusion":
                root_op, dot_where, f = info(sub)
                out[name] = (f"fusion({root_op})", dot_where or where, f)
            else:
                out[name] = (op, where, flops)
    return out


def static_flops(dump: str) -> float:
    """module_flops of the largest optimized module in an --xla_dump_to folder."""
    files = glob.glob(os.path.join(dump, "*after_optimizations.txt"))
    return module_flops(open(max(files, key=os.path.getsize)).read())


def module_flops(text: str) -> float:
    """Dot and convolution FLOPs of one execution of an optimized HLO module's text,
    while bodies times trip count.

    The trip count is XLA's known_trip_count where given (jax 0.10), else the largest
    integer constant of the loop condition (the scan length; jax 0.4.13 dumps).
    """
    inst = re.compile(
        r"\s*(?:ROOT )?%?([\w.\-]+) = (\w+)\[([\d,]*)\]\S* ([\w\-]+)\((.*)"
    )
    tup = re.compile(
        r"\s*(?:ROOT )?%?([\w.\-]+) = \(.*\) (while|call|conditional)\((.*)"
    )
    comps, shapes, comp = collections.defaultdict(list), {}, None
    for line in text.splitlines():
        head = re.match(r"^(?:ENTRY )?%?([\w.\-]+) [^=]*\{$", _uncomment(line))
        if head:
            comp = head.group(1)
            continue
        m = inst.match(line)
        if m:
            name, _, dims, op, rest = m.groups()
            shapes[name] = [int(d) for d in dims.split(",") if d]
            comps[comp].append((name, op, rest))
            continue
        m = tup.match(line)
        if m:
            comps[comp].append((m.group(1), m.group(2), m.group(3)))

    def trips(rest: str) -> int:
        known = re.search(r'known_trip_count":\{"n":"(\d+)"', rest)
        if known:
            return int(known.group(1))
        cond = re.search(r"condition=%?([\w.\-]+)", rest).group(1)
        consts = [
            int(c)
            for _, op, r in comps[cond]
            if op == "constant"
            for c in re.findall(r"^(-?\d+)\)", r)
        ]
        return max(consts, default=1)

    def total(c: str, seen: frozenset = frozenset()) -> float:
        f = 0.0
        for name, op, rest in comps.get(c, []):
            if op in ("dot", "convolution"):
                f += _op_flops(op, rest, shapes, shapes.get(name, []))
            elif op == "while":
                body = re.search(r"body=%?([\w.\-]+)", rest).group(1)
                if body not in seen:
                    f += trips(rest) * total(body, seen | {body})
            else:
                for sub in re.findall(
                    r"(?:calls|to_apply|branch_computations)=\{?%?([\w.\-]+)", rest
                ):
                    if sub not in seen and op in (
                        "fusion",
                        "call",
                        "conditional",
                        "custom-call",
                    ):
                        f += total(sub, seen | {sub})
        return f

    entry = re.search(r"^ENTRY %?([\w.\-]+)", text, re.M).group(1)
    return total(entry)


def _op_flops(op: str, rest: str, shapes: dict, out: list) -> float:
    """FLOPs of one dot or convolution instruction (0 for other ops)."""
    if op == "dot":
        return _dot_flops(rest, shapes, out)
    return _conv_flops(rest, shapes, out) if op == "convolution" else 0.0


def _dot_flops(rest: str, shapes: dict, out: list) -> float:
    """2 x output elements x the contracted size of the left operand."""
    lhs = re.match(r"%?([\w.\-]+)", rest).group(1)
    con = re.search(r"lhs_contracting_dims=\{([\d,]*)\}", rest)
    k = 1
    for d in con.group(1).split(",") if con and con.group(1) else []:
        k *= shapes.get(lhs, [1] * (int(d) + 1))[int(d)]
    return 2.0 * k * float(max(1, _prod(out)))


def _conv_flops(rest: str, shapes: dict, out: list) -> float:
    """2 x output elements x the kernel's multiply-adds per output (its size over 'o').

    An input dilated by lhs_dilate (a strided convolution's input gradient) holds zeros
    between its entries; the multiply-adds with them are not counted.
    """
    rhs = re.findall(r"%?([\w.\-]+)", rest.split(")")[0])[1]
    labels = re.search(r"dim_labels=\w+_(\w+)->", rest).group(1)
    if "batch_group_count" in rest:  # not emitted for our models; fail loudly if it is
        raise ValueError(f"convolution with batch_group_count: {rest[:120]}")
    kernel = shapes.get(rhs, [])
    per_out = _prod(kernel) / max(1, kernel[labels.index("o")]) if kernel else 0
    dil = re.search(r"lhs_dilate=([\dx]+)", rest)
    zeros = _prod(int(d) for d in dil.group(1).split("x")) if dil else 1
    return 2.0 * _prod(out) * per_out / zeros


def _uncomment(line: str) -> str:
    return re.sub(r"/\*.*?\*/", "", line)


def _prod(xs) -> int:
    n = 1
    for x in xs:
        n *= x
    return n


def _short(where: str) -> str:
    """The last few module scopes of an op_name (enough to tell which network)."""
    return "/".join(where.split("/")[-5:])


def kind_of(name: str) -> str:
    base = re.sub(r"\.\d+$", "", name.replace(".clone", ""))
    return re.sub(r"\.\d+", "", base)


@dataclasses.dataclass(frozen=True)
class Options:
    flops: str = opt("", "HLO dump: print static dot and convolution FLOPs")
    hlo: str = opt("", "an --xla_dump_to folder: ops by source line, fusions by root")
    top: int = opt(25, "rows of each table")
    json: str = opt("", "also write the tables to this JSON file")


def main() -> None:
    got = parse_options(Options, None, __doc__, positional=True, words="[TRACE_DIR]")
    if len(got.words) > 1:
        refuse(f"one trace folder, not {len(got.words)} (see --help)")
    args = got.options
    trace = got.words[0] if got.words else ""
    if args.flops:
        print(
            f"{static_flops(args.flops) / 1e9:.1f} GFLOP in dots and convolutions per execution"
        )
        if not trace:
            return
    found = glob.glob(os.path.join(trace, "**", "*.xplane.pb"), recursive=True)
    path = sorted(found)[-1]
    times = exclusive(path)
    times = collections.Counter(
        {k: v for k, v in times.items() if not k.startswith(SKIP) and v > 0}
    )
    index = hlo_index(args.hlo) if args.hlo else {}
    total = sum(times.values())
    by_kind, by_src = collections.Counter(), collections.Counter()
    rows = []
    for name, ns in times.items():
        kind, where, flops = index.get(name, (kind_of(name), "?", 0.0))
        if flops:
            kind = "dot, or fusion with dots"
        by_kind[kind] += ns
        by_src[_short(where)] += ns
        rows.append((ns, name, _short(where)))
    print(f"{path}\nop time {total / 1e9:.2f} s (exclusive, all threads)")
    print("\n-- top ops --")
    for ns, name, where in sorted(rows, reverse=True)[: args.top]:
        print(f"{ns / 1e6:10.1f} ms {100 * ns / total:5.1f}%  {name}  {where}")
    for title, c in (("kind", by_kind), ("source", by_src)):
        print(f"\n-- top {title}s --")
        for k, v in c.most_common(args.top):
            print(f"{v / 1e6:10.1f} ms {100 * v / total:5.1f}%  {k}")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(
                {
                    "trace": path,
                    "total_s": total / 1e9,
                    "by_kind_ms": {k: v / 1e6 for k, v in by_kind.most_common(40)},
                    "by_source_ms": {k: v / 1e6 for k, v in by_src.most_common(40)},
                    "top_ops_ms": {k: v / 1e6 for k, v in times.most_common(40)},
                },
                f,
                indent=1,
            )


if __name__ == "__main__":
    main()
