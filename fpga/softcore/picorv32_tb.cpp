// PicoRV32 (the RTL of LiteX's pythondata-cpu-picorv32), verilated, on the machine of
// machine.h laid out as QEMU's virt: the firmware's RV32 image for QEMU runs here unchanged
// but for its cycle counter (the `softcore` feature).
//
// Usage: picorv32_tb FIRMWARE.elf UART.out [MAX_CYCLES]. Prints the cycles run; exits 0 when
// the firmware wrote 0x5555 to the exit device, non-zero on a trap, a bus error, another exit
// code or the cycle limit.
#include <cstdio>
#include <memory>

#include "Vpicorv32.h"
#include "machine.h"
#include "verilated.h"

int main(int argc, char** argv) {
    uint64_t max_cycles = 0;
    auto owned = machine_from_args(argc, argv, VIRT, max_cycles);
    if (!owned) return 2;
    Machine& machine = *owned;
    auto context = std::make_unique<VerilatedContext>();
    auto core = std::make_unique<Vpicorv32>(context.get());
    core->resetn = 0;
    for (int i = 0; i < 4; ++i) {
        core->clk = 0;
        core->eval();
        core->clk = 1;
        core->eval();
    }
    core->resetn = 1;
    uint64_t cycles = 0;
    while (cycles < max_cycles && machine.status() < 0) {
        core->clk = 0;
        core->eval();
        // The memory answers in the cycle it is asked (mem_ready with mem_valid).
        core->mem_ready = 0;
        if (core->mem_valid) {
            uint32_t data;
            if (!machine.access(core->mem_addr, core->mem_wstrb, core->mem_wdata, data)) {
                std::fprintf(stderr, "bus error: %s 0x%08x at cycle %llu\n", core->mem_wstrb ? "write" : "read",
                             core->mem_addr, (unsigned long long)cycles);
                return 3;
            }
            core->mem_rdata = data;
            core->mem_ready = 1;
        }
        core->eval();
        core->clk = 1;
        core->eval();
        ++cycles;
        if (core->trap) {
            std::fprintf(stderr, "trap (illegal or misaligned instruction) at cycle %llu\n", (unsigned long long)cycles);
            return 4;
        }
    }
    return finish(machine, cycles);
}
