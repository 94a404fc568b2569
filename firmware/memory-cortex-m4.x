/* QEMU mps2-an386 (Cortex-M4F): 4 MiB SSRAM1 at 0x0 holds the image, 4 MiB SSRAM2/3 at 0x2000_0000 the data. */
MEMORY
{
  FLASH : ORIGIN = 0x00000000, LENGTH = 4M
  RAM   : ORIGIN = 0x20000000, LENGTH = 4M
}
