`timescale 1ns/1ps
// Three comparator outputs: one 8-pulse 40 kHz burst, rx1 1 us and rx2 2.5 us after rx0.
module tb;
  reg rx0 = 0, rx1 = 0, rx2 = 0;
  task burst0; integer i; begin for (i = 0; i < 8; i = i + 1) begin rx0 = 1; #12500; rx0 = 0; #12500; end end endtask
  task burst1; integer i; begin for (i = 0; i < 8; i = i + 1) begin rx1 = 1; #12500; rx1 = 0; #12500; end end endtask
  task burst2; integer i; begin for (i = 0; i < 8; i = i + 1) begin rx2 = 1; #12500; rx2 = 0; #12500; end end endtask
  initial begin
    $dumpfile("icarus.vcd");
    $dumpvars(0, tb);
    #100000;
    fork
      burst0;
      begin #1000 burst1; end
      begin #2500 burst2; end
    join
    #100000 $finish;
  end
endmodule
