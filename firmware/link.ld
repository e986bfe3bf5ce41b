/* One block RAM for code and data from address 0, where both cores start.
 * The build (soc/firmware.py) writes this script into its directory after a line
 * that sets RAM_SIZE. */
ENTRY(_start)
MEMORY { ram (rwx) : ORIGIN = 0, LENGTH = RAM_SIZE }
SECTIONS
{
    .text : { *(.text.start) *(.text .text.*) } > ram
    .rodata : { *(.rodata .rodata.* .srodata .srodata.*) } > ram
    .data : { *(.data .data.* .sdata .sdata.*) } > ram
    .bss (NOLOAD) : {
        . = ALIGN(4);
        __bss_start = .;
        *(.bss .bss.* .sbss .sbss.* COMMON)
        . = ALIGN(4);
        __bss_end = .;
    } > ram
    __stack_top = ORIGIN(ram) + LENGTH(ram);
    /DISCARD/ : { *(.comment) *(.riscv.attributes) *(.note*) *(.eh_frame*) }
}
