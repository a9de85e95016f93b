"""Mission planning for multi-UAV data collection and TDoA positioning in a WSN.

Pure: no sockets, no clock reads, no printing. Progress goes through callbacks.
"""
