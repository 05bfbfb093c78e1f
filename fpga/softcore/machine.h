// The machine the firmware's RV32 image expects, for the soft-core harnesses: 16 MiB of RAM
// that answers in the cycle it is asked (no wait states), a 16550 UART's transmit and
// line-status registers, and the exit device (0x5555: success), at the addresses of a board.
#pragma once
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <memory>
#include <vector>

struct Board {
    uint32_t ram_base, uart, exit_device;
};
// QEMU virt's layout (PicoRV32 runs the QEMU image unchanged).
constexpr Board VIRT{0x80000000u, 0x10000000u, 0x00100000u};
// RAM below 0x8000_0000 and the devices above: VexRiscv as LiteX builds it caches only
// addresses with bit 31 clear.
constexpr Board LITEX{0x40000000u, 0xF0000000u, 0xF0100000u};

class Machine {
  public:
    static constexpr uint32_t RAM_SIZE = 16u << 20;

    Machine(Board board, FILE* uart) : board_(board), uart_(uart), ram_(RAM_SIZE, 0) {}
    ~Machine() { std::fclose(uart_); }
    Machine(const Machine&) = delete;
    Machine& operator=(const Machine&) = delete;

    // Copies the ELF's loadable segments into RAM; false if it is not a 32-bit RISC-V ELF that fits.
    bool load_elf(const char* path) {
        FILE* f = std::fopen(path, "rb");
        if (!f) return false;
        std::vector<uint8_t> elf;
        uint8_t buffer[65536];
        size_t n;
        while ((n = std::fread(buffer, 1, sizeof buffer, f)) > 0) elf.insert(elf.end(), buffer, buffer + n);
        std::fclose(f);
        if (elf.size() < 52 || std::memcmp(elf.data(), "\x7f" "ELF", 4) != 0 || elf[4] != 1 ||
            le<uint16_t>(elf, 18) != 243)
            return false;
        uint32_t phoff = le<uint32_t>(elf, 28);
        uint16_t phentsize = le<uint16_t>(elf, 42), phnum = le<uint16_t>(elf, 44);
        for (uint16_t i = 0; i < phnum; ++i) {
            size_t ph = phoff + size_t(i) * phentsize;
            if (ph + 32 > elf.size()) return false;
            if (le<uint32_t>(elf, ph) != 1) continue;  // PT_LOAD
            uint32_t offset = le<uint32_t>(elf, ph + 4), paddr = le<uint32_t>(elf, ph + 12);
            uint32_t filesz = le<uint32_t>(elf, ph + 16);
            if (paddr < board_.ram_base || uint64_t(paddr - board_.ram_base) + filesz > RAM_SIZE ||
                uint64_t(offset) + filesz > elf.size())
                return false;
            std::memcpy(ram_.data() + (paddr - board_.ram_base), elf.data() + offset, filesz);
        }
        return true;
    }

    // One bus access to the word at `address` (byte lanes `strobe`; 0 reads). False on a bus
    // error (nothing there).
    bool access(uint32_t address, uint32_t strobe, uint32_t wdata, uint32_t& rdata) {
        address &= ~3u;
        rdata = 0;
        if (address >= board_.ram_base && address - board_.ram_base < RAM_SIZE) {
            uint8_t* word = ram_.data() + (address - board_.ram_base);
            for (int b = 0; b < 4; ++b) {
                if (strobe & (1u << b)) word[b] = uint8_t(wdata >> (8 * b));
                rdata |= uint32_t(word[b]) << (8 * b);
            }
            return true;
        }
        if (address == board_.uart) {
            if (strobe & 1u) std::fputc(int(wdata & 0xffu), uart_);
            return true;
        }
        if (address == board_.uart + 4) {
            rdata = 0x20u << 8;  // line status (offset 5): the transmitter is empty
            return true;
        }
        if (address == board_.exit_device && strobe) {
            status_ = (wdata & 0xffffu) == 0x5555u ? 0 : int(wdata & 0xffffu);
            return true;
        }
        return false;
    }

    // -1 while running; then 0 for success or the firmware's exit code.
    int status() const { return status_; }

  private:
    template <typename T>
    static T le(const std::vector<uint8_t>& bytes, size_t at) {
        T value = 0;
        for (size_t i = 0; i < sizeof(T); ++i) value |= T(bytes.at(at + i)) << (8 * i);
        return value;
    }

    Board board_;
    FILE* uart_;
    std::vector<uint8_t> ram_;
    int status_ = -1;
};

// The harnesses' command line, `FIRMWARE.elf UART.out [MAX_CYCLES]`: the machine with the
// firmware loaded, or null after saying why (exit status 2).
inline std::unique_ptr<Machine> machine_from_args(int argc, char** argv, Board board, uint64_t& max_cycles) {
    if (argc < 3) {
        std::fprintf(stderr, "usage: %s FIRMWARE.elf UART.out [MAX_CYCLES]\n", argv[0]);
        return nullptr;
    }
    FILE* uart = std::fopen(argv[2], "wb");
    if (!uart) {
        std::fprintf(stderr, "%s: cannot write\n", argv[2]);
        return nullptr;
    }
    auto machine = std::make_unique<Machine>(board, uart);
    if (!machine->load_elf(argv[1])) {
        std::fprintf(stderr, "%s: not a 32-bit RISC-V ELF for RAM at 0x%08x\n", argv[1], board.ram_base);
        return nullptr;
    }
    max_cycles = argc > 3 ? std::strtoull(argv[3], nullptr, 10) : 2000000000ull;
    return machine;
}

// The end of a run: prints the cycles and gives the process's exit status (0 when the
// firmware exited with 0x5555, 5 when it never exited).
inline int finish(const Machine& machine, uint64_t cycles) {
    std::printf("cycles %llu\n", (unsigned long long)cycles);
    if (machine.status() < 0) {
        std::fprintf(stderr, "no exit after %llu cycles\n", (unsigned long long)cycles);
        return 5;
    }
    return machine.status();
}
