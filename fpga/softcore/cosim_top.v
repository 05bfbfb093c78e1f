// The box co-simulated (fpga/softcore/cosim_tb.cpp): PicoRV32 beside the edge encoder's FIFO
// (edge_fifo, written by fpga/cosim_sources.py from Amaranth). The core's memory bus and the
// FIFO's read port go to the harness, which maps the FIFO onto the bus.
module cosim_top (
    input clk,
    input resetn,
    output trap,
    output mem_valid,
    output mem_instr,
    input mem_ready,
    output [31:0] mem_addr,
    output [31:0] mem_wdata,
    output [3:0] mem_wstrb,
    input [31:0] mem_rdata,
    input [7:0] pixel,
    input valid,
    input last,
    input [15:0] line,
    input [7:0] threshold,
    input [7:0] saturation,
    output [162:0] r_data,
    output r_rdy,
    input r_en,
    output overflow,
    output [15:0] dropped
);
    picorv32 #(
        .COMPRESSED_ISA(1), .ENABLE_MUL(1), .ENABLE_DIV(1), .ENABLE_COUNTERS(1), .ENABLE_COUNTERS64(1),
        .PROGADDR_RESET(32'h80000000)
    ) cpu (
        .clk(clk), .resetn(resetn), .trap(trap),
        .mem_valid(mem_valid), .mem_instr(mem_instr), .mem_ready(mem_ready), .mem_addr(mem_addr),
        .mem_wdata(mem_wdata), .mem_wstrb(mem_wstrb), .mem_rdata(mem_rdata),
        .pcpi_wr(1'b0), .pcpi_rd(32'b0), .pcpi_wait(1'b0), .pcpi_ready(1'b0), .irq(32'b0)
    );
    wire too_long;
    edge_fifo fifo (
        .clk(clk), .rst(!resetn), .pixel(pixel), .valid(valid), .last(last), .line(line),
        .threshold(threshold), .saturation(saturation), .clear(1'b0),
        .r_data(r_data), .r_en(r_en), .r_rdy(r_rdy), .overflow(overflow), .dropped(dropped), .too_long(too_long)
    );
endmodule
