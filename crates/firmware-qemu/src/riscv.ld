/* QEMU virt (RV32): the ELF is loaded into RAM at 0x80000000 with -bios none. */
/* RAM: QEMU virt's at 0x80000000, or another board's (build.rs writes riscv-memory.x). */
INCLUDE riscv-memory.x
ENTRY(_start)
SECTIONS
{
  .text : { KEEP(*(.text.start)) *(.text .text.*) } > RAM
  .rodata : ALIGN(4) { *(.srodata .srodata.*) *(.rodata .rodata.*) } > RAM
  .data : ALIGN(4) { *(.sdata .sdata.*) *(.data .data.*) } > RAM
  .bss (NOLOAD) : ALIGN(4) { __bss_start = .; *(.sbss .sbss.*) *(.bss .bss.*) . = ALIGN(4); __bss_end = .; } > RAM
  _stack_top = ORIGIN(RAM) + LENGTH(RAM);
  /DISCARD/ : { *(.eh_frame) }
}
