-- Three comparator outputs as std_logic: 'U' until driven, weak 'L' from a pull-down
-- while idle, one 8-pulse 40 kHz burst each; rx1 1 us and rx2 2.5 us after rx0.
library ieee;
use ieee.std_logic_1164.all;

entity tb is
end entity;

architecture sim of tb is
  signal rx0, rx1, rx2 : std_logic;
  procedure burst(signal rx : out std_logic; delay : time) is
  begin
    wait for delay;
    for i in 1 to 8 loop
      rx <= '1'; wait for 12.5 us;
      rx <= 'L'; wait for 12.5 us;
    end loop;
  end procedure;
begin
  rx0 <= 'L' after 10 us;
  rx1 <= 'L' after 10 us;
  rx2 <= 'L' after 10 us;
  process begin burst(rx0, 100 us); wait; end process;
  process begin burst(rx1, 101 us); wait; end process;
  process begin burst(rx2, 102.5 us); wait; end process;
end architecture;
