"""Hardware-in-the-loop exchange: the CDPR-HIL protocol, the socket FMU, the peer.

See ``docs/hil-protocol.md``. Submodules: :mod:`.protocol` (wire format), :mod:`.socket_fmu_slave`
(the generic socket slave bundled into socket FMUs), :mod:`.build` (``build_socket_fmu``),
:mod:`.server` (the peer, ``cdpr-fcn hil serve``), :mod:`.substitute` (put a socket component in
place of a local one). Nothing is imported here, so that importing the protocol stays cheap.
"""
