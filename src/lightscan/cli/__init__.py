"""The ``lightscan`` command (thin: parse, call the library, print)."""
