"""Process models: what propagates the nominal state between aiding epochs, and its error dynamics.

A process model provides, compiled: the nominal propagation over an input interval, the system
matrix F of the error state, the continuous process noise G Q G^T, and the injection of an
estimated error into the nominal state (the error-state reset is then dx = 0). ``ins`` is the
strapdown INS driven by an IMU.
"""
