// The box co-simulated: the edge encoder in logic (fpga/edge_encoder.py's EdgeFifo, Verilog
// from Amaranth) and PicoRV32 in one verilated design (cosim_top.v), on the machine of
// machine.h. The harness plays a camera's frame into the encoder, one pixel a clock with
// blanking between lines, from when the firmware writes START; it maps the FIFO's read port
// onto the bus (the registers the firmware's `cosim` board support reads):
//   +0  status: bit 0 an event waiting, bit 1 the frame over, bits 16-31 events dropped
//   +4 .. +28  the waiting event in seven words; reading +28 takes it
//   +32 start (write)
//
// Usage: cosim_tb FIRMWARE.elf UART.out FRAME.gray WIDTH HEIGHT THRESHOLD [BLANKING]
#include <cstdio>
#include <cstdlib>
#include <memory>
#include <vector>

#include "Vcosim_top.h"
#include "event_fields.h"
#include "machine.h"
#include "verilated.h"

namespace {
constexpr uint32_t FIFO = 0x20000000u;

uint64_t field(const Vcosim_top& top, int offset, int width) {
    uint64_t value = 0;
    for (int b = 0; b < width; ++b) {
        int bit = offset + b;
        value |= uint64_t((top.r_data[bit / 32] >> (bit % 32)) & 1u) << b;
    }
    return value;
}

// Word `k` (0-6) of the waiting event as the firmware reads it.
uint32_t event_word(const Vcosim_top& top, int k) {
    auto f = [&](int offset, int width) { return uint32_t(field(top, offset, width)); };
    switch (k) {
        case 0: return f(EVENT_LINE) | f(EVENT_LEADING) << 16;
        case 1: return f(EVENT_TRAILING) | (f(EVENT_BEFORE_VALID) | f(EVENT_AFTER_VALID) << 1 | f(EVENT_SATURATED) << 2) << 16;
        case 2: return f(EVENT_WEIGHT);
        case 3: return uint32_t(field(top, EVENT_WEIGHT_X));
        case 4: return uint32_t(field(top, EVENT_WEIGHT_X) >> 32);
        case 5: return f(EVENT_BEFORE) | f(EVENT_FIRST) << 16;
        default: return f(EVENT_LAST) | f(EVENT_AFTER) << 16;
    }
}
}  // namespace

int main(int argc, char** argv) {
    uint64_t max_cycles = 0;
    if (argc < 7) {
        std::fprintf(stderr, "usage: %s FIRMWARE.elf UART.out FRAME.gray WIDTH HEIGHT THRESHOLD [BLANKING]\n", argv[0]);
        return 2;
    }
    auto owned = machine_from_args(3, argv, VIRT, max_cycles);
    if (!owned) return 2;
    Machine& machine = *owned;
    const unsigned width = std::strtoul(argv[4], nullptr, 10), height = std::strtoul(argv[5], nullptr, 10);
    const unsigned threshold = std::strtoul(argv[6], nullptr, 10);
    const unsigned blanking = argc > 7 ? std::strtoul(argv[7], nullptr, 10) : 100;
    std::vector<uint8_t> frame(size_t(width) * height);
    FILE* f = std::fopen(argv[3], "rb");
    if (!f || std::fread(frame.data(), 1, frame.size(), f) != frame.size()) {
        std::fprintf(stderr, "%s: not a %ux%u 8-bit frame\n", argv[3], width, height);
        return 2;
    }
    std::fclose(f);

    auto context = std::make_unique<VerilatedContext>();
    auto top = std::make_unique<Vcosim_top>(context.get());
    top->threshold = threshold;
    top->saturation = 255;
    top->resetn = 0;
    for (int i = 0; i < 4; ++i) {
        top->clk = 0;
        top->eval();
        top->clk = 1;
        top->eval();
    }
    top->resetn = 1;
    bool started = false;
    size_t pixel = 0;       // next pixel of the frame
    unsigned idle = 0;      // blanking clocks left before the next line
    unsigned settle = 8;    // clocks after the last pixel until the frame counts as over
    uint64_t cycles = 0, start_cycle = 0;
    while (cycles < 2000000000ull && machine.status() < 0) {
        top->clk = 0;
        top->eval();
        // The camera: one pixel a clock once started, `blanking` idle clocks after each line.
        top->valid = 0;
        top->last = 0;
        if (started && pixel < frame.size()) {
            if (idle > 0) {
                --idle;
            } else {
                top->pixel = frame[pixel];
                top->line = unsigned(pixel / width);
                top->valid = 1;
                top->last = (pixel + 1) % width == 0;
                if (top->last) idle = blanking;
                ++pixel;
            }
        } else if (started && settle > 0) {
            --settle;
        }
        bool over = started && pixel == frame.size() && settle == 0;
        top->r_en = 0;
        top->mem_ready = 0;
        if (top->mem_valid) {
            uint32_t address = top->mem_addr & ~3u, data = 0;
            if (address >= FIFO && address <= FIFO + 32) {
                uint32_t k = (address - FIFO) / 4;
                if (k == 0) {
                    data = uint32_t(top->r_rdy) | uint32_t(over && !top->r_rdy) << 1 | uint32_t(top->dropped) << 16;
                } else if (k <= 7) {
                    data = top->r_rdy ? event_word(*top, int(k) - 1) : 0;
                    if (k == 7 && top->r_rdy) top->r_en = 1;  // taken at this clock edge
                } else if (top->mem_wstrb) {
                    started = true;
                    start_cycle = cycles;
                }
            } else if (!machine.access(top->mem_addr, top->mem_wstrb, top->mem_wdata, data)) {
                std::fprintf(stderr, "bus error: %s 0x%08x at cycle %llu\n", top->mem_wstrb ? "write" : "read",
                             top->mem_addr, (unsigned long long)cycles);
                return 3;
            }
            top->mem_rdata = data;
            top->mem_ready = 1;
        }
        top->eval();
        top->clk = 1;
        top->eval();
        ++cycles;
        if (top->trap) {
            std::fprintf(stderr, "trap at cycle %llu\n", (unsigned long long)cycles);
            return 4;
        }
    }
    std::printf("frame from start %llu cycles, ", (unsigned long long)(cycles - start_cycle));
    return finish(machine, cycles);
}
