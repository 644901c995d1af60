"""Time synchronization over sockets: wire protocol, synchronizer server, clients.

This package knows step counts and opaque state frames, not robots.
"""
