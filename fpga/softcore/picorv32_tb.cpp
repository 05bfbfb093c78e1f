// PicoRV32 (the RTL of LiteX's pythondata-cpu-picorv32, verilated) with the machine the
// firmware's RV32 image expects (QEMU virt's layout): 16 MiB of RAM at 0x8000_0000 that
// answers in the cycle it is asked (no wait states), a 16550 UART's transmit and line-status
// registers at 0x1000_0000, and the exit device at 0x0010_0000.
//
// Usage: picorv32_tb FIRMWARE.elf UART.out [MAX_CYCLES]. Prints the cycles run; exits 0 when
// the firmware wrote 0x5555 to the exit device, non-zero on a trap, a bus error, another exit
// code or the cycle limit.
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <vector>

#include "Vpicorv32.h"
#include "verilated.h"

namespace {
constexpr uint32_t RAM_BASE = 0x80000000u;
constexpr uint32_t RAM_SIZE = 16u << 20;
constexpr uint32_t UART = 0x10000000u;
constexpr uint32_t EXIT_DEVICE = 0x00100000u;

template <typename T>
T read_le(const std::vector<uint8_t>& bytes, size_t at) {
    T value = 0;
    for (size_t i = 0; i < sizeof(T); ++i) value |= T(bytes.at(at + i)) << (8 * i);
    return value;
}

// Copies the ELF's loadable segments into RAM; false if it is not a 32-bit RISC-V ELF that fits.
bool load_elf(const char* path, std::vector<uint8_t>& ram) {
    FILE* f = std::fopen(path, "rb");
    if (!f) return false;
    std::vector<uint8_t> elf;
    uint8_t buffer[65536];
    size_t n;
    while ((n = std::fread(buffer, 1, sizeof buffer, f)) > 0) elf.insert(elf.end(), buffer, buffer + n);
    std::fclose(f);
    if (elf.size() < 52 || std::memcmp(elf.data(), "\x7f" "ELF", 4) != 0 || elf[4] != 1 || read_le<uint16_t>(elf, 18) != 243)
        return false;
    uint32_t phoff = read_le<uint32_t>(elf, 28);
    uint16_t phentsize = read_le<uint16_t>(elf, 42), phnum = read_le<uint16_t>(elf, 44);
    for (uint16_t i = 0; i < phnum; ++i) {
        size_t ph = phoff + size_t(i) * phentsize;
        if (read_le<uint32_t>(elf, ph) != 1) continue;  // PT_LOAD
        uint32_t offset = read_le<uint32_t>(elf, ph + 4), paddr = read_le<uint32_t>(elf, ph + 12);
        uint32_t filesz = read_le<uint32_t>(elf, ph + 16);
        if (paddr < RAM_BASE || uint64_t(paddr - RAM_BASE) + filesz > RAM_SIZE || uint64_t(offset) + filesz > elf.size())
            return false;
        std::memcpy(ram.data() + (paddr - RAM_BASE), elf.data() + offset, filesz);
    }
    return true;
}
}  // namespace

int main(int argc, char** argv) {
    if (argc < 3) {
        std::fprintf(stderr, "usage: %s FIRMWARE.elf UART.out [MAX_CYCLES]\n", argv[0]);
        return 2;
    }
    std::vector<uint8_t> ram(RAM_SIZE, 0);
    if (!load_elf(argv[1], ram)) {
        std::fprintf(stderr, "%s: not a 32-bit RISC-V ELF for RAM at 0x80000000\n", argv[1]);
        return 2;
    }
    FILE* uart = std::fopen(argv[2], "wb");
    if (!uart) {
        std::fprintf(stderr, "%s: cannot write\n", argv[2]);
        return 2;
    }
    uint64_t max_cycles = argc > 3 ? std::strtoull(argv[3], nullptr, 10) : 2000000000ull;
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
    int status = -1;
    while (cycles < max_cycles && status < 0) {
        core->clk = 0;
        core->eval();
        core->mem_ready = 0;
        if (core->mem_valid) {
            uint32_t address = core->mem_addr & ~3u;
            uint32_t strobe = core->mem_wstrb;
            if (address >= RAM_BASE && address - RAM_BASE < RAM_SIZE) {
                uint8_t* word = ram.data() + (address - RAM_BASE);
                if (strobe) {
                    for (int b = 0; b < 4; ++b)
                        if (strobe & (1u << b)) word[b] = uint8_t(core->mem_wdata >> (8 * b));
                } else {
                    core->mem_rdata = uint32_t(word[0]) | uint32_t(word[1]) << 8 | uint32_t(word[2]) << 16 |
                                      uint32_t(word[3]) << 24;
                }
            } else if (address == UART) {
                if (strobe & 1u) std::fputc(int(core->mem_wdata & 0xffu), uart);
                core->mem_rdata = 0;
            } else if (address == UART + 4) {
                core->mem_rdata = 0x20u << 8;  // line status (offset 5): the transmitter is empty
            } else if (address == EXIT_DEVICE && strobe) {
                status = (core->mem_wdata & 0xffffu) == 0x5555u ? 0 : int(core->mem_wdata & 0xffffu);
            } else {
                std::fprintf(stderr, "bus error: %s 0x%08x at cycle %llu\n", strobe ? "write" : "read",
                             core->mem_addr, (unsigned long long)cycles);
                return 3;
            }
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
    std::fclose(uart);
    std::printf("cycles %llu\n", (unsigned long long)cycles);
    if (status < 0) {
        std::fprintf(stderr, "no exit after %llu cycles\n", (unsigned long long)cycles);
        return 5;
    }
    return status;
}
