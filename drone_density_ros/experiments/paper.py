"""The paper's printed numbers, transcribed from its text (Drones 2026, 10, 139).

Kept as the *strings* the paper prints, so a comparison is "to the printed digit": a
computed value matches when formatted with the same number of decimals it gives the same
text. Sources: Table 1 and Table 2 (Section 5.3.2), Section 5.1 (N <= 22), Section 5.2
(rho_dyn 4.08 m, rho_dyn_jam 1.52 m, N_dyn_jam 6.28), the static packing limits in the
captions of Tables 1 and 2, and the authors' published Figure 7 counts.
"""

from __future__ import annotations

__all__ = ['TABLE1', 'TABLE2', 'TABLE2_RADII', 'PACKING_LIMITS', 'WORKED_EXAMPLE', 'FIGURE7',
           'FIGURE7_TEXT_CUBE9_COUNT', 'HORIZON_SWEEP_CLAIMS']

TABLE1 = {
    (1.0, 1.0): ('1.250', '46.3'), (1.0, 2.5): ('2.562', '5.4'), (1.0, 3.5): ('4.062', '1.3'), (1.0, 5.0): ('7.250', '0.2'),
    (3.0, 1.0): ('1.083', '71.2'), (3.0, 2.5): ('1.521', '25.7'), (3.0, 3.5): ('2.021', '11.0'), (3.0, 5.0): ('3.083', '3.1'),
    (5.0, 1.0): ('1.050', '78.2'), (5.0, 2.5): ('1.312', '40.0'), (5.0, 3.5): ('1.613', '21.6'), (5.0, 5.0): ('2.250', '7.9'),
}
"""Table 1, [0,8]^3, r_s = 1 m: (U_max [m/s^2], V_max [m/s]) -> (rho_dyn_jam [m], N_dyn_jam) as printed."""

TABLE2_RADII = (1.0, 1.5, 2.0)
"""Safety radii of the three column pairs of Table 2 [m]."""

TABLE2 = {
    (1.0, 1.0): (('1.250', '66.0'), ('1.750', '24.0'), ('2.250', '11.3')),
    (1.0, 2.5): (('2.562', '7.7'), ('3.062', '4.5'), ('3.562', '2.9')),
    (1.0, 3.5): (('4.062', '1.9'), ('4.562', '1.4'), ('5.062', '1.0')),
    (1.0, 5.0): (('7.250', '0.3'), ('7.750', '0.3'), ('8.250', '0.2')),
    (3.0, 1.0): (('1.083', '101.4'), ('1.583', '32.5'), ('2.083', '14.3')),
    (3.0, 2.5): (('1.521', '36.6'), ('2.021', '15.6'), ('2.521', '8.0')),
    (3.0, 3.5): (('2.021', '15.6'), ('2.521', '8.0'), ('3.021', '4.7')),
    (3.0, 5.0): (('3.083', '4.4'), ('3.583', '2.8'), ('4.083', '1.9')),
    (5.0, 1.0): (('1.050', '111.3'), ('1.550', '34.6'), ('2.050', '15.0')),
    (5.0, 2.5): (('1.312', '57.0'), ('1.812', '21.6'), ('2.312', '10.4')),
    (5.0, 3.5): (('1.613', '30.7'), ('2.112', '13.7'), ('2.612', '7.2')),
    (5.0, 5.0): (('2.250', '11.3'), ('2.750', '6.2'), ('3.250', '3.8')),
}
"""Table 2, [0,9]^3: (U, V) -> one (rho_dyn_jam, N_dyn_jam) pair per radius of :data:`TABLE2_RADII`."""

PACKING_LIMITS = {('[0,8]^3', 1.0): '90', ('[0,9]^3', 1.0): '128', ('[0,9]^3', 1.5): '38', ('[0,9]^3', 2.0): '16',
                  ('[0,5]^3', 1.0): '22'}
"""Static packing limits N <= floor(delta3 |Omega| / V(B_r)): captions of Tables 1-2 and Section 5.1."""

WORKED_EXAMPLE = {'rho_dyn_m': '4.08', 'rho_dyn_jam_m': '1.52', 'n_dyn_jam': '6.28', 'packing_limit': '22'}
"""Section 5.1-5.2, [0,5]^3, r = 1 m, V = 2.5 m/s, U = 3 m/s^2."""

FIGURE7 = {
    # [0,8]^3, r_s = 1 m, (Qp, R) = (6, 1): (U, V) -> (expected = floor N_dyn_jam, resolved)
    ('cube8', 1.0, 5.0, 5.0): (7, 7),
    ('cube8', 1.0, 1.0, 5.0): (0, 0),
    ('cube8', 1.0, 3.0, 2.5): (25, 24),
    ('cube8', 1.0, 5.0, 3.5): (21, 18),
    ('cube8', 1.0, 3.0, 3.5): (10, 8),
    # [0,9]^3: (r, U, V) -> (expected, resolved)
    ('cube9', 2.0, 1.0, 2.5): (2, 2),
    ('cube9', 2.0, 3.0, 5.0): (1, 0),
    ('cube9', 1.5, 3.0, 5.0): (2, 2),
    ('cube9', 1.5, 1.0, 2.5): (4, 2),
    ('cube9', 1.0, 3.0, 5.0): (4, 3),
    ('cube9', 1.0, 1.0, 2.5): (7, 7),
}
"""The authors' published Figure 7 counts: (domain, r [m], U [m/s^2], V [m/s]) -> (expected, resolved).

The expected count is the floor of the Tables' N_dyn_jam except for (U3, V3.5) in [0,8]^3,
printed 11.0 in Table 1 and 10 in Figure 7."""

FIGURE7_TEXT_CUBE9_COUNT = 7
"""Section 5.3.2 and the Figure 7 caption say seven [0,9]^3 configurations; the published results list six."""

HORIZON_SWEEP_CLAIMS = {
    'runs': 712,
    'success_up_to_n': 6,
    'all_fail_n': 8,
    'jerk_short_horizon': 1500.0,
    'best_horizons': (4, 7),
}
"""Section 5.3.1 / Figure 2: 712 runs; "up to six drones can be coordinated"; "with eight drones,
no configuration succeeds"; jerk "exceeding 1500" at very short horizons; H = 4..7 the best
trade-off."""
