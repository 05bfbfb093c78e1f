// VexRiscv (LiteX's pythondata-cpu-vexriscv, the IMAC variant: RV32IMAC, 4 KiB instruction and
// data caches, Wishbone buses), verilated, on the machine of machine.h laid out as LiteX does.
//
// Usage: vexriscv_tb FIRMWARE.elf UART.out [MAX_CYCLES]; as picorv32_tb.
#include <cstdio>
#include <memory>

#include "VVexRiscv.h"
#include "machine.h"
#include "verilated.h"

int main(int argc, char** argv) {
    uint64_t max_cycles = 0;
    auto owned = machine_from_args(argc, argv, LITEX, max_cycles);
    if (!owned) return 2;
    Machine& machine = *owned;
    auto context = std::make_unique<VerilatedContext>();
    auto core = std::make_unique<VVexRiscv>(context.get());
    core->externalResetVector = LITEX.ram_base;
    core->timerInterrupt = 0;
    core->softwareInterrupt = 0;
    core->externalInterruptArray = 0;
    core->reset = 1;
    for (int i = 0; i < 8; ++i) {
        core->clk = 0;
        core->eval();
        core->clk = 1;
        core->eval();
    }
    core->reset = 0;
    uint64_t cycles = 0;
    while (cycles < max_cycles && machine.status() < 0) {
        core->clk = 0;
        core->eval();
        // Both buses answer in the cycle they ask (Wishbone's combinational acknowledge).
        core->iBusWishbone_ACK = 0;
        core->iBusWishbone_ERR = 0;
        if (core->iBusWishbone_CYC && core->iBusWishbone_STB) {
            uint32_t data;
            if (!machine.access(core->iBusWishbone_ADR << 2, 0, 0, data)) {
                std::fprintf(stderr, "bus error: fetch 0x%08x at cycle %llu\n", core->iBusWishbone_ADR << 2,
                             (unsigned long long)cycles);
                return 3;
            }
            core->iBusWishbone_DAT_MISO = data;
            core->iBusWishbone_ACK = 1;
        }
        core->dBusWishbone_ACK = 0;
        core->dBusWishbone_ERR = 0;
        if (core->dBusWishbone_CYC && core->dBusWishbone_STB) {
            uint32_t data;
            uint32_t strobe = core->dBusWishbone_WE ? core->dBusWishbone_SEL : 0;
            if (!machine.access(core->dBusWishbone_ADR << 2, strobe, core->dBusWishbone_DAT_MOSI, data)) {
                std::fprintf(stderr, "bus error: %s 0x%08x at cycle %llu\n", strobe ? "write" : "read",
                             core->dBusWishbone_ADR << 2, (unsigned long long)cycles);
                return 3;
            }
            core->dBusWishbone_DAT_MISO = data;
            core->dBusWishbone_ACK = 1;
        }
        core->eval();
        core->clk = 1;
        core->eval();
        ++cycles;
    }
    return finish(machine, cycles);
}
