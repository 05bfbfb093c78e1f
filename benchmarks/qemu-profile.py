"""Instruction profile of the firmware under QEMU (RV32IMC, or Cortex-M7 with --arm), by
source line: which code the instruction counts of `scripts/firmware-qemu` are spent in.

QEMU's `-d in_asm,exec,nochain` log gives every translated block's instructions and every
block execution; the executions between two reads of the instruction counter (`minstret`)
(`minstret` on RV32, SysTick's current value in `instructions` on the M7) are one phase of
crates/firmware-qemu/src/main.rs: 0 = the PRIMAS frame through the pipeline, 1 = the dark
frame, 2 = the frame's runs as edge events with grey values, 3 = the same without, 4–7 =
comparator events of 30 × 4, 30 × 20, 10 × 4 and 10 × 20 bars. Each executed instruction is mapped to its (inlined) function and line by
`llvm-symbolizer`.

Run (after scripts/firmware-qemu has built the firmware):
    python3 benchmarks/qemu-profile.py [PHASE] [--outer FUNCTION] [--arm]
"""

import argparse
import collections
import re
import subprocess
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
TARGETS = {
    "rv32": ("riscv32imc-unknown-none-elf",
             ["qemu-system-riscv32", "-M", "virt", "-bios", "none"],
             # The instruction counter's low word.
             lambda line: "minstret" in line and "minstreth" not in line),
    "arm": ("thumbv7em-none-eabihf",
            ["qemu-system-arm", "-M", "mps2-an500", "-semihosting"],
            # SysTick's current-value register, read in an out-of-line function.
            lambda line: "#0xe018" in line and "movw" in line),
}


def elf_of(arch):
    return ROOT / f"crates/firmware-qemu/target/{TARGETS[arch][0]}/release/primas-firmware"


def trace(arch, log):
    """Runs the firmware under QEMU, logging translated blocks and their executions."""
    _, qemu, is_counter_read = TARGETS[arch]
    subprocess.run(
        qemu + ["-nographic", "-monitor", "none", "-icount", "shift=0", "-kernel", str(elf_of(arch)),
                "-serial", "null", "-d", "in_asm,exec,nochain", "-D", str(log)],
        check=True, timeout=300)
    blocks, executions, current, counter_reads = {}, [], None, set()
    for line in open(log, errors="replace"):
        if line.startswith("IN:"):
            current = []
            continue
        m = re.match(r"0x([0-9a-f]{8}):\s+\S+\s+(.*)", line)
        if m and current is not None:
            pc = int(m.group(1), 16)
            current.append(pc)
            if is_counter_read(m.group(2)):
                counter_reads.add(pc)
            continue
        m = re.match(r"Trace \d+: \S+ \[[0-9a-f]+/([0-9a-f]+)/", line)
        if m:
            pc = int(m.group(1), 16)
            if current:
                blocks[pc] = current
                current = None
            executions.append(pc)
    return blocks, executions, counter_reads


def main():
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("phase", type=int, nargs="?", default=2)
    parser.add_argument("--outer", help="only code inlined into this function (name prefix)")
    parser.add_argument("--top", type=int, default=25)
    parser.add_argument("--arm", action="store_true", help="the Cortex-M7 build instead of RV32IMC")
    args = parser.parse_args()
    arch = "arm" if args.arm else "rv32"
    with tempfile.TemporaryDirectory() as tmp:
        blocks, executions, reads = trace(arch, Path(tmp) / "trace.log")
    marks = [i for i, pc in enumerate(executions) if any(p in reads for p in blocks.get(pc, []))]
    start, end = marks[2 * args.phase], marks[2 * args.phase + 1]
    counts = collections.Counter()
    for pc in executions[start + 1:end]:
        for p in blocks.get(pc, []):
            counts[p] += 1
    addrs = sorted(counts)
    out = subprocess.run(["llvm-symbolizer", "--inlining", "--functions=short", "-C", f"--obj={elf_of(arch)}"]
                         + [hex(a) for a in addrs], capture_output=True, text=True, check=True).stdout
    by_function, by_outer, by_line = collections.Counter(), collections.Counter(), collections.Counter()
    for addr, chunk in zip(addrs, out.strip().split("\n\n")):
        lines = chunk.split("\n")
        frames = [(lines[i], re.sub(r".*/(src|library)/", "", lines[i + 1])) for i in range(0, len(lines) - 1, 2)]
        chain = [f for f, _ in frames if f not in ("run", "primas_main", "main")]
        outer = chain[-1] if chain else frames[0][0]
        if args.outer and not outer.startswith(args.outer):
            continue
        by_function[frames[0][0]] += counts[addr]
        by_outer[outer] += counts[addr]
        by_line[f"{frames[0][0]} @ {frames[0][1]}"] += counts[addr]
    total = sum(by_function.values())
    print(f"phase {args.phase}: {total} instructions")
    for title, table in [("outermost function", by_outer), ("innermost function", by_function), ("line", by_line)]:
        print(f"== by {title}")
        for key, n in table.most_common(args.top):
            print(f"{n:9d} {100 * n / max(total, 1):5.1f} %  {key}")


if __name__ == "__main__":
    main()
