"""Writes what the co-simulation (scripts/softcore, fpga/softcore/cosim_tb.cpp) builds from the
logic: the Verilog of the 8-bit `EdgeFifo` as module `edge_fifo`, and `event_fields.h`, each
event field's bit offset and width in the FIFO's words (`EVENT_LINE` … as `offset, width`).

Run: .venv/bin/python fpga/cosim_sources.py DIR
"""

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from edge_encoder import EdgeFifo, event_layout  # noqa: E402


def main():
    from amaranth.back import verilog

    out = Path(sys.argv[1])
    out.mkdir(parents=True, exist_ok=True)
    (out / "edge_fifo.v").write_text(verilog.convert(EdgeFifo(8), name="edge_fifo"))
    layout = event_layout(8)
    lines = ["// Written by fpga/cosim_sources.py: the 8-bit event's fields, `offset, width`.", "#pragma once"]
    lines += [f"#define EVENT_{name.upper()} {field.offset}, {field.width}" for name, field in layout]
    (out / "event_fields.h").write_text("\n".join(lines) + "\n")


if __name__ == "__main__":
    main()
