"""Interop with other neural simulators. Nengo (`spikeosc.interop.nengo`) is an optional extra:
importing this package never imports nengo."""
