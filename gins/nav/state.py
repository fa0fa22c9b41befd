"""Names of the error-state blocks and the nominal-state layout.

Error state (eq. 22, DESIGN section 7), position errors in metres:
``POS`` dE dN dU | ``VEL`` dVE dVN dVU | ``ATT`` phiE phiN phiU | ``BA`` accel bias x y z |
``BG`` gyro bias x y z; the 21-state form appends the random-walk parts ``BA_RW``, ``BG_RW``
(then ``BA``/``BG`` are the Gauss-Markov parts and the bias is their sum).
Errors are estimated minus true; ``C_est = (I - [phi x]) C_true``.

Nominal state vector (``NOM``): q_b^n [w x y z] (0:4), v^n ENU (4:7), lat, lon [rad], h [m] (7:10),
accel bias (10:13), gyro bias (13:16).
"""

POS, VEL, ATT, BA, BG = slice(0, 3), slice(3, 6), slice(6, 9), slice(9, 12), slice(12, 15)
BA_RW, BG_RW = slice(15, 18), slice(18, 21)

Q, V, LAT, LON, H, NBA, NBG = slice(0, 4), slice(4, 7), 7, 8, 9, slice(10, 13), slice(13, 16)
NOMINAL_SIZE = 16
