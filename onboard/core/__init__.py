"""The per-UAV autonomy core: no I/O, no clock; time and messages in, commands and messages out."""
