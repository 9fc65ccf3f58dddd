"""The pure core: the mathematics and the decisions.

numpy only: no sockets, files, clocks or asyncio; time, where it matters, is
an argument. Everything here is tested without a network, a camera or a
sleep.
"""
