"""Identification of an OFC with a bank of recursive DFTs (paper section 6, eq. 18-20): the
paper's rule and a frequency-selective one (the default).

Frequency grid (eq. 19, corrected)
----------------------------------
The band [f_min, f_max] is covered by M non-overlapping bins, highest first.  Bin l has
``N_l`` samples, full width ``1/(N_l Ts)`` Hz, centre ``f_l`` and edges ``[lower_l, upper_l]``:

- ``upper_1 = f_max``, ``upper_l = lower_{l-1}``;
- ``N_l Ts = 2 / upper_l`` (two periods of the highest frequency of the bin), hence
  ``N_1 = 2/(f_max Ts)``, ``N_l = 2 N_{l-1}`` and ``lower_l = upper_l / 2 = lower_{l-1} / 2``
  (the printed eq. 19, ``lower_l = omega_{l-1}/2``, has a typo: the recursion is on the edges);
- ``f_l = (lower_l + upper_l)/2 = 0.75 upper_l``, so ``f_l N_l Ts = 1.5`` for every bin:
  a window holds exactly 1.5 periods of the bin centre, ``W^N = e^{-j 3 pi} = -1`` and the
  centre is bin 3 of a 2N-point FFT.

``N_1`` must be an integer, so ``f_max`` must satisfy ``2/(f_max Ts)`` integer (checked; the
error message offers the nearest admissible values).  ``M = max(1, round(log2(f_max/f_min)))``
(the paper's choice: [0.15, 10] Hz, Ts = 0.01 s gives M = 6, centres 7.5 ... 0.234375 Hz,
N = 20 ... 640).  The lowest covered frequency, ``covered_min_hz = f_max / 2^M`` (0.15625 Hz
there), can then lie slightly *above* f_min; ``strict=True`` uses ``ceil`` so that f_min is
covered.

Per-bin threshold
-----------------
``J_th,freq = A_id (N/2) J_n`` with ``J_n = 2/pi`` (paper).  The paper's bound
``|X|/(N/2) > 2/pi`` holds for the positive-frequency term ``(1/2)|sin(dw N Ts/2)/sin(dw Ts/2)|``
of a real sinusoid anywhere in the bin.  For a *real* sinusoid the negative-frequency image
adds a phase-dependent term: at a bin edge and worst phase, the full-window ``|Y_N|`` is only
about 0.80 of the threshold for unit amplitude, and the best partial sum ``max_{K<=N} |Y_K|``
over all bins about 0.951 (numerically, for the paper's grid, over the whole band and all
phases).  So an oscillation of residual amplitude ``>= A_id / 0.95`` anywhere in the covered
band exceeds some bin's threshold within that bin's first window, whatever its phase (not
necessarily its own bin: see below).

Selectivity of partial sums (``min_fill``)
------------------------------------------
A partial sum over K << N samples has a bandwidth ~1/(K Ts), much wider than the bin, and a
1.5-period window does not reject a constant: ``|sum_{i<K} W^i| = |1 - W^K|/|1 - W|`` reaches
``1/sin(3 pi/(2N)) ~ 2N/(3 pi)`` at K = N (``W^N = -1``; nearly so at K ~ N/3), 2/3 of the
unit-amplitude threshold ``N/pi``.  Hence any quasi-static residual component (slow compared
with the bin) above ``~1.5 A_id`` (1.49 A_id for N = 20) exceeds the threshold of the highest
bin.  With the paper's rule (identify on any partial sum: ``min_fill = 0``, the default) a
low-frequency oscillation well above A_id is identified quickly but in a wrong, higher bin (a
1.5 Hz sinusoid of amplitude 2 A_id fires the 7.5 or 3.75 Hz bin for most phases), and a large
non-oscillatory residual (a bias) is classified as an OFC.  ``min_fill = 1`` (full windows
only, :func:`dft_grid`) makes a sinusoid fire its own bin (1.5 Hz at 2 A_id: the 1.875 Hz bin
after its N = 80 samples), at the price of waiting N samples; it still does not reject a
constant >= 1.5 A_id.

Frequency-selective rule (``identification = "selective"``, the default)
------------------------------------------------------------------------
The paper's rule (``identification = "paper"``, above) names whichever bin crosses its
threshold first, and a short top window does not reject slower signals.  The selective rule
keeps the bank (restart windows, the same Y sums, O(M) work per sample, no FFT) and adds, per
bin and window, four running sums and one shared ring buffer of N_max running sums; a bin may
identify only at the end of a *full* window (K = N) and only if these tests pass:

1. **Amplitude** (mean removed): ``|Y - mean(r) C_Y| > J_th,freq`` with ``C_Y = sum_{i<N}
   W^i``, i.e. ``|sum_i (r_i - mean) W^i|``: a constant residual contributes nothing.
2. **Frequency gate**: with ``b_k`` the sum of the last ``L = round(N/6)`` samples (6: the
   default ``dft_gate_divisor``; running
   sums ``C_k``: ``b_k = C_k - C_{k-L}``) and ``e_k = b_k - 2 b_{k-L} + b_{k-2L}`` (second
   difference at lag L), ``P = sum e_{k-L} (e_k + e_{k-2L})`` and ``Q = sum e_{k-L}^2`` over
   the window's samples k (taps back to the bank start, not before).  For *any* sinusoid of
   frequency f (any phase, any amplitude) plus any ramp, ``e_k + e_{k-2L} = 2 cos(2 pi f L Ts)
   e_{k-L}`` exactly, so ``P/Q = 2 cos(2 pi f L Ts)``; the gate accepts ``2 cos(2 pi upper_l L
   Ts) <= P/Q <= 2 cos(2 pi lower_l L Ts)`` (monotonic: ``2 pi upper L Ts <= 2 pi/3``), i.e.
   f inside the bin's edges (widened by ``GATE_MARGIN`` = 2 % relative at the edges shared
   with a neighbour -- the rule's frequency resolution there: a frequency within 2 % of an
   edge belongs to both bins -- and by ``OUTER_GATE_MARGIN`` = 10 % beyond the band's outer
   edges where no neighbour bin exists).
   Constants and ramps give ``e = 0``; slow components give ``P/Q ~ 2`` (frequency ~ 0) and
   are rejected.  The gate also needs ``Q/n_terms > (0.05 A_id G_min)^2 / 2`` (G_min: the
   smallest gain of the b/e filter over the bin), so that round-off on a pure ramp never
   opens it.

3. **Lower-bin dominance** (``dominance`` = lambda > 0, ``dft_dominance`` of the FDD file;
   1.0 in the shipped ``configs/fdd.toml``, 0 = off): the bin's normalised magnitude
   ``rho_l = |Y'_l|/(N_l/2)`` must be at least ``lambda rho_m`` for every lower-frequency bin
   m whose current window is partial (``K_m < N_m`` samples), ``rho_m = |Y_m - mean_m C_K|
   /(K_m/2)`` with ``C_K = sum_{i<K} W_m^i = (1 - W_m^K)/(1 - W_m)`` (from the bin's phase
   factor ``s = W^K``: O(1) per bin, no stored window).  A short bin's window sees only a
   fraction of a slow oscillation: without the test, slow solid OFCs of the cruise band at
   1-1.2 A_req(f) were named by a higher bin whose window held 0.85 periods of the OFC in the
   median (446 of 449 wrong-bin runs; ``scripts/solid_identification_study.py``).  The
   residual's leakage into that window passes the amplitude test, and the gate, whose terms
   in a first window cover only its last L samples, misjudges the frequency; the harmonics
   of those residuals are small (the largest of the 2nd-5th: 3.8 % of the fundamental in the
   median, 13.8 % at most), so they are not the cause.  The longer bins, still filling,
   already hold more of the slow component, and the test defers the short bin until they
   have spoken.  A bin one of whose
   earlier full windows passed the amplitude and gate tests is *confirmed* and is tested with
   the smaller factor ``lambda_c`` (``dominance_confirmed``, ``dft_dominance_confirmed`` of the
   FDD file, in [0, lambda]; 0.4 shipped; 0 waives the test): with lambda a slow drift under a
   faster OFC -- a solid OFC's residual in turbulence -- would defer it indefinitely and a weak
   OFC that passes only now and then would be missed, while with no test at all a higher bin
   names more slow solid OFCs: over the cruise band's 10 000 solid validation runs
   (``campaigns/band-identification.toml``) lambda_c = 0.4 instead of 0 halves the wrong bins
   (0.86 % against 1.86 %) at the same share of late runs (0.16 %).  Measured (the tests of
   ``tests/fdd/test_dft_dominance.py``): 8 mm sinusoids at 0.2-0.9 Hz with 10-20 % third
   harmonic and a drift: right bin 16 % without, 88 % with lambda = 1; stationary sinusoids
   1.3-10 A_id over the band, all phases: still 100 % right, but a tone within ~15 % above a
   lower bin edge may wait for a second window of its bin (14 % of those runs): worst delay
   2.36 periods instead of 2.00.

4. **Neighbour decision** (``dft_neighbour_rule = "gate"``, shipped; ``"ratio"`` is the rule
   before it and the default for files without the key): the windows of bin l + 1 are twice
   as long as those of bin l and start with them, so each window end of bin l + 1 is also
   one of bin l.  When both pass every test above at that step, bin l + 1's gate -- the
   longer window, twice the gate terms -- decides on which side of their shared edge the
   oscillation lies: ``P_{l+1} < 2 cos(2 pi upper_{l+1} L_{l+1} Ts) Q_{l+1}`` (frequency
   above the edge, not widened) keeps bin l, otherwise bin l + 1, and the other is dropped
   (each adjacent pair judged on the candidates before any is dropped).  It costs no delay:
   the pair is decided at the step where both passed.  Why: the gate's estimate is an
   energy-weighted mean over the e-filtered spectrum, and the filter weights the upper part
   of a bin most (``gate_gain`` rises like ``sin^3``), so harmonics, noise and the loop's
   reaction bias a window's frequency away from the tone -- upwards for the closed-loop liquid
   OFCs: over 3000 recorded runs of the cruise band at 1-1.2 A_req(f), each of the 13 wrong
   bins under the ratio rule was bin l at the window end it shares with bin l + 1, for a tone
   2-5 % below their edge; that window's gate read 0.1-5.6 % above the tone's frequency and
   the gate over the whole run 0.5-2.2 % above it, while numpy.fft of the run peaks at the
   tone (a session script on the recordings of ``scripts/identification_replay.py``, seed
   12); the larger ratio was bin l's.
5. **Edge deferral** (``dft_edge_deferral`` = delta, 0.05 shipped, 0 = none and the default
   for files without the key; at most :data:`MAX_DEFERRAL`): a bin l < M - 1 whose passing
   window's gate puts the frequency less than delta above its lower edge, ``P_l >=
   2 cos(2 pi lower_l (1 + delta) L_l Ts) Q_l``, does not name it at a window end that bin
   l + 1 does not share; at the next one, which it shares, the neighbour decision applies.
   For a tone at that edge the delay grows from one window of bin l (one period) to two.
6. **Dominance signal** (``dft_dominance_signal = "residual_or_rod"``, shipped; ``"residual"``
   is the rule before it and the default for files without the key): the bank also runs the
   measured rod position y through the same windows and phasors (its DFT and window sums, two
   more complex sums per bin: still O(M) per sample), and a bin passes the dominance test of
   item 3 if it passes it on r_id *or* on y (its ``rho_l`` against the largest ``rho_m`` of
   the lower bins' partial windows, both of the same signal).  The amplitude test and the gate
   stay on r_id.  Why: under a solid OFC the rod follows the OFC, not the command, so r_id =
   y - (model of the command) carries the control law's command running away from the rod
   (in the cruise clearance's solid band worst case u went from -6 to +17 mm in 14 s while y
   stayed within -7.5..-4.8 mm), and the lower bins' partial windows of r_id see that drift and
   defer the right bin, while y carries the OFC alone; under a liquid OFC r_id is the clean
   one and y carries the command.  A slow OFC is in both signals, so the test still defers a
   higher bin for it in both.  Replayed on the recorded runs of
   ``scripts/identification_replay.py`` (the cruise band, level flight, light or moderate
   turbulence, J_th 0.71, with items 4 and 5; late / worst theta_det / wrong bin): 3000 solid
   runs at 1-1.2 A_req(f) (seed 11) 0.60 % / 1.441 / 1.00 % on r_id alone, 0 / 0.906 / 0.90 %
   on r_id or y; 3000 liquid runs (seed 12) 0 / 0.903 / 0 either way.  Two variants measured
   and not shipped: the test on whichever signal has the smaller lower-bin content (solid
   0 / 0.917 / 0.63 % in that replay, but in the cruise clearance it made liquid worst cases
   late: liquid 0.5 Hz theta_det 0.603 -> 1.137, 7 Hz 0.630 -> 1.097, the band 0.614 ->
   1.069, replayed on those worst cases: there y, read for its smaller lower-bin content,
   failed the test that r_id passed), and the gate on y as well (0.23-1.23 % of the liquid runs
   named in a wrong bin instead of 0); with the shipped rule, a gate that passes on r_id or
   on y (``Rule(gate="residual_or_rod")`` of the replay) names 0.83 % of 3000 liquid runs
   (seed 62) in a wrong bin against 0.03 %, though it removes the solid late runs (seed 61:
   0.03 % -> 0).
7. **Rod veto** (``dft_rod_veto`` = k and ``dft_rod_veto_misfit`` = m; **not shipped**: k = 0 in
   ``configs/fdd.toml``, the default for files without the key, m = 1 without its key; only with
   item 6's ``"residual_or_rod"``, which feeds y to the bank): the bank also keeps the gate sums
   of y (its own ring buffer of running sums, P_y, Q_y) and, for both signals, ``S = sum (e_k +
   e_{k-2L})^2`` over the same terms -- O(M) more work per sample.  ``rho^2 = P^2/(Q S)`` is the
   squared correlation between ``e_k + e_{k-2L}`` and ``e_{k-L}``: exactly 1 for a sinusoid plus
   any ramp (the identity of item 2), below 1 when the gated window holds anything else.  A bin
   that passes every test on r_id is dropped where y's gate fails, ``1 - rho_y^2 < k (1 -
   rho_r^2)`` and ``1 - rho_y^2 < m``: y's window is the clearly better single-sinusoid fit and
   puts the frequency outside the bin.  Why: under a solid OFC y carries the OFC alone (the
   actuator follows the oscillation, not the command) and r_id carries the control law's
   reaction as well; in the solid runs named in a wrong bin (29 runs of seed 71 below), 25 were
   named across an edge within 12 % of their frequency, where r_id's gate read it 3-32 % off in
   the window that named it (the other four, slow tones named one or two bins up, 2.5-4.9 times
   the frequency); y's within 5 % in 27 of them (near 0 Hz in the other two), with rho^2
   0.996-1.000 on y in those 27 and 0.12-0.998 on r_id.  Under a liquid OFC r_id is the pure one
   and y carries the command's motion, so y is rarely the better fit and the veto rarely acts
   (it cannot open a bin, only close one). Replayed on recorded runs of the cruise band (level
   flight, light or moderate turbulence, J_th 0.736; ``python scripts/identification_replay.py``
   rules, 3000 runs per set; wrong bin / theta_det > 1 / worst theta_det, without -> with the
   veto at k = 0.25): solid at 1-1.2 A_req(f) (seed 71) 0.97 % / 0.03 % / 1.033 -> 0.10 % / 0.17
   % / 1.344; solid at 1-4 A_req(f) (seed 81) 0.50 % / 0 / 0.907 -> 0.03 % / 0 / 0.907; liquid
   at 1-1.2 A_req(f) (seed 72) 0 / 0 / 0.888 -> 0 / 0 / 0.944; liquid at 1-4 A_req(f) (seed 82)
   0 / 0 / 0.874, unchanged.  With k = 1 the solid figures were alike but liquid runs waited a
   window more (worst 0.995 and 1.021); k = 0.5 gave k = 1's liquid figures.  Measured and
   rejected on the same recordings: the gate on r_id *and* y (solid 0.03 % wrong, but liquid
   0.13 % wrong and 0.30 % late), per window the gate of the better-fitting signal (liquid 0.13
   % wrong: in a bin's first window, whose gate has only its last N - 5L terms, y looked the
   better fit by chance), the gate of the signal with the smaller lower-bin content (liquid 0.90
   % wrong), the neighbour decision by the gate with more terms (solid 4.73 % wrong against 0.97
   %: the upper bin's gate, whose filter weights the upper part of its bin, is biased upwards at
   its lower edge), and a veto only within 25 % beyond an edge (solid 0.17 % and 0.07 % wrong).
   In the cruise clearance (``clearance run campaigns/cruise-clearance.toml``, 2026-12-25: k =
   0.25 on commit fa5c670, k = 0.25 and m = 0.005 on d24ad5d; per criterion 8000 fresh
   validation runs of the frequency error) the veto named every validation run of solid 0.5 and
   1.5 Hz in the right bin (8 and 5 wrong before; 3 and 0 with m), the solid band's wrong bins
   fell from 48 to 14 (and, with k alone, the frequency-error searches of both solid point cases
   found no wrong bin), but liquid 0.5 Hz became late: theta_det 0.608 -> 1.140 with and without
   m (both searches, and the validation's re-evaluation at 1.138). Its worst case (exported,
   simulated again and its windows recomputed): the 0.47 Hz bin's first window, r_id's gate at
   0.496 Hz with misfit 0.079 and y's at 0.655 Hz with misfit 0.0009 -- 55 gate terms of a first
   window that a smooth signal fits with a sinusoid by chance -- so y vetoed the right bin;
   without m the case of the run before had y's misfit 0.0114, which m = 0.005 stops.  The
   random runs of the replay hold no such case (with m the liquid sets were unchanged): the
   searches found it. So the rule is implemented, tested and off: a design that trades a liquid
   OFC's identification time for the solid OFCs' frequency is not one the clearance can ship.
   The replay script lists two further conditions measured (y's magnitude in the bin, y's
   lower-bin content), neither usable.
8. **Staggered windows** (``dft_hop`` = d, ``dft_first_deferral`` = delta_1): each bin keeps d
   restart windows, started N/d samples apart after the bank start (the bank's columns ``l d +
   s``, :func:`bank_columns`; d times the per-bin state, still O(M d) work per sample), so bin l
   judges a full window ``[i N/d, i N/d + N)`` every N/d samples instead of every N.  Every
   window is judged as in items 1-7 (its gate's taps reach back to the bank start, so the window
   ending at ``N + i N/d`` has ``min(N, N - 5L + i N/d)`` gate terms); per bin, the column whose
   window ends at this step is the candidate; the dominance test reads, per lower bin, its
   longest window still partial (none where one of its windows ends now); a bin is confirmed
   once a window of any of its columns passed; the window ends of bin l + 1 are those of bin l
   with ``i >= d`` and ``d + i`` even, where the neighbour decision applies and the deferrals
   wait.  With delta_1 > 0 a candidate whose gate has fewer than N terms (the first windows
   after the alarm) and reads the frequency less than delta_1 above its lower edge waits for
   such a shared window end too.  Why: the late and wrong-bin identifications of items 3-7 are
   decided in a bin's first window, whose gate has only N - 5L terms (about N/6); with restart
   windows a bin that waits loses a whole window (one to two periods), with staggered windows
   N/d, so the rule can afford to wait where the first window is ambiguous, and the rod veto
   (item 7, without its misfit floor) costs a liquid OFC a quarter window instead of a
   window.  Replayed on the recorded runs of item 7 (``python scripts/identification_replay.py``,
   :func:`replay_overlapping`; J_th 0.736, 3000 runs per set; wrong bin / theta_det > 1 / worst /
   median theta_det):

   ========================  ==============================  ==============================
   rule                      solid, 1-1.2 A_req (seed 71)    solid, 1-4 A_req (seed 81)
   ========================  ==============================  ==============================
   restart windows           0.97 % / 0.03 % / 1.033 / 0.565  0.50 % / 0 / 0.907 / 0.554
   d = 4                     4.40 % / 0 / 0.853 / 0.533       1.33 % / 0 / 0.832 / 0.524
   d = 4, k = 0.25, 0.25     0 / 0 / 0.928 / 0.612            0 / 0 / 0.899 / 0.596
   ========================  ==============================  ==============================

   ========================  ==============================  ==============================
   rule                      liquid, 1-1.2 A_req (seed 72)   liquid, 1-4 A_req (seed 82)
   ========================  ==============================  ==============================
   restart windows           0 / 0 / 0.888 / 0.564            0 / 0 / 0.874 / 0.539
   d = 4                     0.10 % / 0 / 0.860 / 0.547       0.07 % / 0 / 0.829 / 0.521
   d = 4, k = 0.25, 0.25     0 / 0 / 0.942 / 0.626            0 / 0 / 0.922 / 0.598
   ========================  ==============================  ==============================

   (``k = 0.25, 0.25``: the rod veto k = 0.25 without the misfit floor and delta_1 = 0.25.)
   The staggered windows alone name more runs early and more in a wrong bin (more windows,
   more chances); with the veto and delta_1 every set is named right and in time.  Also
   measured: d = 2 with the veto and delta_1 = 0.15 (solid 0.03 % / 0.03 % / 1.018 and 0 / 0 /
   0.875, liquid 0 / 0 / 0.919 and 0 / 0 / 0.880), d = 4 with delta_1 = 0.15 or 0.2 (solid
   seed 71: 0.10 % and 0.07 % wrong), d = 4, k = 0.25, delta_1 = 0.25 with the misfit floor
   0.005 (solid seed 71: 0.20 % wrong), and a minimum number of gate terms instead of delta_1
   (0.4 N: solid 1.47 % late, 2.07 % wrong).  The shipped clearance's worst cases (exported,
   simulated to their end and replayed): solid 0.5 Hz 1.083 -> 0.683, solid 1.5 Hz (1 mm)
   3.675 -> 0.675, solid 7 Hz 1.120 -> 0.770, the solid band's 10.0 Hz case 2.166 -> 1.000,
   liquid 0.5 / 1.5 / 7 Hz 0.608 / 0.855 / 0.653 unchanged, the liquid band 0.958 -> 0.631,
   and every frequency-error worst case (solid 0.5 and 1.5 Hz, both bands) named in its bin;
   the liquid 0.5 Hz case that the veto made late on restart windows (1.140) 0.740.
   ``tests/fdd/test_dft_hop.py`` checks the kernel and the numpy bank against
   :func:`replay_overlapping` (``scripts/identification_replay.py``) on closed-loop runs, and
   that stationary sinusoids of 1.5, 3 and 10 A_id at 12 phases, at 2 %, 50 % and 98 % of every
   bin, are named in their bin (or across an edge within its 2 %) never later than on restart
   windows alone: the guarantees below, measured on restart windows, hold for the staggered
   ones on those sinusoids.
9. **Clear-dominance exemption** (``dft_first_clear`` = kappa, with delta_1 > 0): a candidate
   whose full window's mean-removed magnitude ``|Y'|/(N/2)`` is at least kappa times every
   lower bin's partial one (the dominance test's magnitudes, on r_id or, with
   ``dominance_rod``, on y) is not held by the first-window deferral of item 8.  Why: the
   deferral waits for the bin below's first full window, up to N_{l+1} = 2 N_l samples after
   the alarm, more than three periods of an OFC some 25 % above the edge once the alarm took
   a quarter of them.  The cruise clearance's solid band worst case with A_id = 0.7 mm
   (3.145 Hz, 1.51 mm, alarmed 0.25 s after its onset) passed the 3.75 Hz bin's amplitude
   test 5.3-fold in its first full window with the gate reading 3.02 Hz, waited 0.4 s and was
   named 1.04 s after the onset (theta_det 1.090).  In its first three full windows the
   candidate's magnitude is 1.42, 0.90 and 1.38 times the lower bins' partial ones on r_id
   and 1.31, 1.42 and 3.30 on y, so with kappa = 1.5 it is named at the third, 0.84 s after
   the onset (theta_det 0.881; ``tests/fdd/test_dft_first_clear.py``).  An OFC below the edge, whose
   first windows' gate reads it above the edge, leaks into the lower bin's partial window
   more than into the candidate's, so the exemption does not reach it (mean-removed
   magnitudes per unit amplitude, mean over 24 phases, of the 40-sample windows at 3.75 and
   1.875 Hz: a 2.3 Hz tone 0.56 and 0.94, a 2.5 Hz tone 0.64 and 0.91, a 3.145 Hz tone 0.87 and
   0.68; a numpy sum over the samples).  Replayed on the recordings of item 7 with A_id = 0.7 mm
   (``scripts/identification_replay.py``, ``Rule(first_clear=...)``; wrong bin / theta_det >
   1 / worst / median, kappa = 0 -> 1.5): solid seed 71 0 / 0 / 0.928 / 0.612 -> 0 / 0 /
   0.863 / 0.592, seed 81 0 / 0 / 0.899 / 0.596 -> 0 / 0 / 0.846 / 0.577, liquid seed 72
   0 / 0 / 0.942 / 0.626 -> 0 / 0 / 0.860 / 0.596, seed 82 0 / 0 / 0.922 / 0.598 -> 0 / 0 /
   0.829 / 0.573; kappa = 2 on r_id or y 0 wrong, worst 0.866 (seed 71), on r_id alone 0.905.
   Also measured and not shipped: delta_1 = 0.2 or 0.15 without the exemption (seed 71: 2 and
   3 of 3000 runs in a wrong bin), and delta_1 shrinking linearly with the gate's terms (3 of
   3000 wrong).  Its cost next to the bin edges (``scripts/edge_identification_study.py``:
   20 000 OFCs within 5 % of an inner edge at 1-1.2 A_req(f), moderate turbulence, the same
   runs with kappa = 0 and 1.5): solid named in a wrong bin 1.070 % -> 1.095 %, liquid 0 ->
   0.010 %, the late share unchanged (solid 0.035 %, liquid 0).  Next to the edges the solid
   wrong-bin share is more than ten times the band's (0.08 % in the clearance's validation): the
   gate's frequency estimate under the loop's response to a solid OFC's onset, open.
10. **The rod's gate in the decision** (``dft_rod_rescue`` = k_r, 0.25 shipped, and
   ``dft_first_deferral_rod`` = delta_y, 0.1 shipped; 0 for files without the keys; both only
   with the rod veto of item 7, whose y gate sums they read, the second only with delta_1 > 0):
   a full window whose gate fails on r_id passes the gate where y's gate passes and y's gated
   window is the clearly better single-sinusoid fit, ``1 - rho_y^2 < k_r (1 - rho_r^2)`` (the
   *rescue*: the rod veto's test the other way round, so a window is judged by y's gate
   exactly where y is the clearly purer signal), and the first-window deferral of item 8 also
   holds a candidate whose gate on y reads the frequency less than delta_y above its lower
   edge.  Why: the clearance of 2026-12-25 (commit 3aca2c7) bounded the solid band at
   theta_det 1.343, a solid 1.196 Hz, 1.49 mm OFC 4 % below the 1.25 Hz edge: the 0.9375 Hz
   bin's r_id gate read 1.32 Hz (misfit 0.017) in its window ending 1.99 s after the alarm and
   1.196 Hz only in the one ending 3.19 s after it, y's 1.196 Hz in both with misfit below
   0.001 (``tests/fdd/test_dft_rod_rescue.py``: 0.865 with the rescue).  In 512 fresh
   turbulence and noise draws of that case (a session script: ``simulate`` with fresh
   ``wind.seed`` and ``run.seed``) 37 were named in the 1.875 Hz bin, in its first windows (15
   or 35 gate terms), where r_id's gate read 1.58-1.79 Hz with misfit up to 0.98 and y's
   1.25-1.29 Hz.  Replayed (``scripts/identification_replay.py``, J_th 0.736; runs late /
   named in a wrong bin / worst theta_det, before -> after item 10):

   ===================================================  =======================  ==================
   recorded runs                                        before                   after
   ===================================================  =======================  ==================
   solid 1-1.2 A_req(f), 3000 (seed 71)                 0 / 0 / 0.863            0 / 0 / 0.855
   solid 1-4 A_req(f), 3000 (seed 81)                   0 / 0 / 0.846            0 / 0 / 0.846
   liquid 1-1.2 A_req(f), 3000 (seed 72)                0 / 0 / 0.860            unchanged
   liquid 1-4 A_req(f), 3000 (seed 82)                  0 / 0 / 0.829            unchanged
   solid within 5 % of an inner edge, 6000 (seed 21)    5 / 70 / 1.151           0 / 63 / 0.958
   liquid within 5 % of an inner edge, 6000 (seed 23)   0 / 0 / 0.853            unchanged
   the 1.196 Hz case, 512 draws                         6 / 37 / 1.307           1 / 3 / 1.307
   the 5.103 Hz frequency-error case, 512 draws         0 / 26 / 0.748           unchanged
   solid 1.5 Hz, 1 mm (below A_req), 512 draws          7 / 0 / 1.510            unchanged
   ===================================================  =======================  ==================

   (the edge sets: ``scripts/edge_identification_study.py``'s draws, 1-1.2 A_req(f), moderate
   turbulence, recorded with ``record``; the last row: the worst case of the clearance run with
   delta_y = 0.25).  The rescue alone: the edge set 0 / 70, the 1.196 Hz draws 1 / 43; the
   deferral on y alone (reach 0.25): 6 / 63 and 6 / 3.  delta_y = 0.05 and 0.25 gave delta_y = 0.1's
   figures on every set but the last, where 0.25 made 11 draws late, and the clearance run with
   0.25 (commit 38aedcc) found that case: solid 1.5 Hz at 1 mm, the 1.875 Hz bin's first window
   passing at 0.79 s with y's gate at 1.504 Hz (20 % above the edge, so held), then held by the
   dominance test until the 0.47 Hz bin named the loop's slow response at 3.19 s (theta_det
   1.680, wrong bin; 0.480 with delta_y = 0.1 and before); y's readings of the 1.196 Hz draws
   lie 0-3.2 % above the edge, within 0.1.  k_r = 0.1 gave k_r = 0.25's figures on every set.
   Measured and not shipped: y's veto on the bin's unwidened edges (solid edge set 5 / 34,
   solid 1-4 A_req(f) 1 late at 1.013), the veto whenever y is the better fit (k = 1) with the
   neighbour decision on y's gate where y fits bin l's window better (solid edge set 6 / 4, but
   liquid edge set 2 / 19), and a neighbour decision that waits while bin l + 1's gate has
   fewer than N/4 terms (solid edge set 8 / 18, liquid edge set 1 late, worst liquid 0.995 and
   1.001).  What remains next to the edges is mostly the neighbour decision at the first shared
   window end, where bin l + 1's gate has ``2 N_l - 5 L_{l+1}`` terms (5 of 40 for the 3.75 Hz
   bin) and both signals' fits are near perfect by construction: open.
11. **The rod veto at k = 0.5** (``dft_rod_veto``, 0.25 shipped from item 8 until 2026-12-25).
   A study of 20 000 solid OFCs within 12 % of an inner edge (``python
   scripts/edge_identification_study.py --kind solid --n 20000 --seed 31 --width 0.12
   --shipped-only``, k = 0.25) named two OFCs an octave away: 2.63 and 2.66 Hz in the 7.5 Hz
   bin, whose 20-sample window spans half a period.  There r_id's gate read 5.08 and 5.79 Hz
   with misfits 1 - rho^2 = 0.53 and 0.63 (no sinusoid), y's 3.32 and 4.27 Hz (failing the
   gate) with misfits 0.165 and 0.304: y was the better fit, but not by the factor 4 of k =
   0.25.  A third, 4.695 Hz named in the 7.5 Hz bin (6.1 % below its edge), had misfits 0.087
   and 0.024.  Replayed (``scripts/identification_replay.py``, A_id 0.6 mm, J_th 0.736; late /
   wrong bin per set, k = 0.25 -> 0.35 -> 0.5 -> 0.75): the three runs 0 / 3 -> 0 / 1 -> 0 / 0
   -> 0 / 0; the 5.103 Hz frequency-error case's 512 draws 0 / 26 -> 24 -> 21 -> 19; the 6000
   solid runs within 5 % of an edge 0 / 64 -> 61 -> 59 -> 53 (worst theta_det 0.958 -> 0.958 ->
   0.964 -> 0.964); the 6000 liquid ones 0 / 0 at every k, but the worst theta_det 0.853 at
   0.25-0.5 and 0.967 at 0.75; the recorded sets at 1-1.2 and 1-4 A_req(f) (3000 each, solid
   and liquid), the 1.196 Hz, solid 1.5 Hz and 9.995 Hz draws and 512 fresh draws of each
   Table 1 worst case of the clearance before (liquid 0.5, 1.5 and 7 Hz, the liquid band,
   solid 0.5 and 7 Hz) unchanged at 0.5 (and at k = 1 on the worst cases' draws).  So k = 0.5:
   with the staggered windows a vetoed bin waits N/4, and the liquid cost that k = 1 had on
   restart windows (item 7) does not appear below 0.75 on those sets.  The cruise clearance
   with k = 0.5 (commit bccc418) found its cost below A_req(f): the liquid 0.5 Hz, 1 mm point
   (A_req 1.05 mm) at 0.998, where k = 0.25 gives 0.865 at the same point and draw (y's gate
   0.943 Hz, misfit 0.031; r_id's 0.500 Hz, 0.064: a ratio of 0.49).  8000 liquid OFCs at
   0.3-0.7 Hz (``python scripts/rod_veto_study.py``): at 1 mm 1 late (1.158) against none
   (worst 0.811); at 1-1.2 A_req(f) the same runs at both k (none late, worst 0.792).  The
   three solid runs need k > 0.31, 0.480 and 0.28, the liquid one is vetoed from k > 0.488: no k
   separates them with a margin.

Measured with both on fresh closed-loop runs of the cruise band (10 000 per kind, A in
[1, 1.2] A_req(f), J_th 0.71: ``python scripts/solid_identification_study.py --kind liquid
--n 10000 --seed 41 --threshold 0.71`` and ``--kind solid --seed 42``; the same runs for each
rule), named in a wrong bin / late / worst theta_det:

==========================  =======================  =======================
rule                        liquid                   solid
==========================  =======================  =======================
shipped (gate, delta 0.05)  0.01 % / 0 / 0.906       1.04 % / 0.79 % / 1.499
no edge deferral            0.01 % / 0 / 0.903       1.21 % / 0.78 % / 1.449
neighbours by ratio         0.30 % / 0 / 0.903       1.93 % / 0.78 % / 1.449
==========================  =======================  =======================

and over the cruise band of ``campaigns/band-identification.toml`` (A_req(f) to 5 mm, up to
moderate turbulence, 10 000 fresh validation runs per kind and criterion): wrong bin liquid
10 -> 0 (delta 0 -> 0.05), solid 44 -> 39; late liquid 0, solid 16 either way; the worst
theta_det searched liquid 0.903 -> 0.916, solid 1.445 -> 1.430.

Several bins still passing at the same step: the largest ``|Y'|/J_th,freq`` wins.  The
selective rule needs ``window = "restart"`` (checked).  For a mixture the gate measures the
e-energy-weighted mean of ``2 cos(2 pi f L Ts)``: two strong tones in different bins may be
named by a bin in
between (not a case of the OFC class, one oscillation).  A tone far above a bin,
``2 pi f L Ts > pi``, aliases in the gate; it needs ``|Y'|`` over the threshold there too and is
identified earlier by its own, shorter, bin.

Guarantees (measured on the paper grid, [0.15, 10] Hz, Ts = 0.01 s, A_id = 1, noise-free
stationary sinusoids started with the bank; the slow tests of
``tests/fdd/test_dft_selective.py`` repeat these measurements):

- the mean-removed full-window magnitude of a unit sinusoid, worst phase, is >= 0.507 N/2
  over each bin (0.507 at the lower edge, 0.542 at the upper, 0.908 at the centre), so every
  sinusoid of residual amplitude ``A >= A_id J_n / 0.507 = 1.256 A_id`` anywhere in the
  covered band is identified at the end of the first window of its own bin, i.e. within
  ``N_l Ts = 2/upper_l``, 1 to 2 periods of f after the bank start; measured over 241
  log-spaced frequencies x 24 phases: 100 % identified in the right bin (on an edge, one of its
  two bins) for A in {1.3, 1.5, 2, 3, 5, 10} A_id, worst delay 2.00 periods; at 1.2 A_id 99.9 %
  (misses at the bottom edge), at 1.0 A_id 98.8 %, never a wrong bin;
- constants, ramps, quadratics and sinusoids below the band (0.05-0.14 Hz), up to 50 A_id,
  and ramps with offsets: never identified (the paper's full-window rule names most of them
  as a band frequency);
- with white residual noise of std sigma (A_id = 0.8 mm; per amplitude 1.3, 2, 5 A_id, 400
  runs: 40 log-spaced frequencies x 10 random phases) the right-bin rate is, worst over the
  amplitudes: sigma = 0.02 mm: 99.5 %; 0.05 mm: 97.0 %; 0.1 mm: 95.25 %; 0.2 mm: 84.5 %
  (with the 2 % edge tolerance; a round-off margin gave 99.75, 97.75, 95.5 and 86.5 %)
  (the paper's full-window rule on such runs: 23-88 %, falling with the amplitude); the
  errors lie next to a bin edge, where the gate's noise decides between the two neighbours.

Input: the identification residual
---------------------------------
The simulator feeds the bank the *ungated* residual ``r_id``
(:func:`clearance.fdd.residual.residual_step_pair`): the saturation gate protects the decision
(eq. 14) while the actuator saturates, but a large OFC opens the gate itself, and a gated
residual is a train of pulses whose spectrum is not the OFC's.

Recursion (eq. 18, 20) and window policies
------------------------------------------
The bank of a scenario starts at the first step where ``start_mask`` is true (paper: the first
alarm, eq. 14) with ``Y = 0``, ``s = 1``.  Each step, for every bin, ``Y <- Y + r s`` then
``s <- W s`` with ``W = e^{-j 2 pi f Ts}``: the first sample is weighted by ``s = 1``, as the
paper's initialisation ``Y_1 = r(t_0)``, ``s_1 = 1``.  After ``K`` samples
``Y = sum_{i<K} r_i W^i``.

- ``"restart"``: once a bin holds ``N`` samples, the next update starts it again
  (``Y = 0``, ``s = 1``) before adding the new sample, so that the state right after the N-th
  sample still holds the complete window.  Noise never accumulates beyond N samples.
- ``"sliding"``: sliding DFT over the last ``N`` samples, ``Y <- Y + r_n s_n - r_{n-N}
  s_n W^{-N}``, from a ring buffer of the last ``N_max`` residual samples; ``s`` is re-normalised
  to unit modulus every step.

Paper rule: a scenario is *identified* at the first step where some bin has
``|Y| > J_th,freq`` (from ``min_count`` samples on); the step index and bin (largest
``|Y|/J_th,freq`` when several exceed at once) are recorded, and the bank stops updating that
scenario (its ``Y`` keeps the values at identification).  The selective rule records the same
way.
"""

from __future__ import annotations

import math
from typing import Any, NamedTuple

import numpy as np

from clearance.errors import RangeError

__all__ = [
    "DftBankState",
    "DOMINANCE_SIGNALS",
    "DftGrid",
    "IDENTIFICATION_RULES",
    "MAX_DEFERRAL",
    "MAX_SAMPLES",
    "NEIGHBOUR_RULES",
    "bin_of_frequency",
    "check_grid_inputs",
    "dft_bank_init",
    "dft_bank_update",
    "dft_grid",
    "dft_grid_from_params",
]

#: Largest admissible window length N_max (samples); bounds the sliding ring buffer.
MAX_SAMPLES = 2**22

_WINDOWS = ("restart", "sliding")
#: Frequency resolution at the bins' shared edges (relative): the selective rule's gate accepts
#: a frequency up to this far beyond its bin's edges, and a frequency this close to an edge
#: belongs to both bins (:func:`bin_of_frequency`, hence ``frequency_correct``).  With a
#: round-off margin only (1e-6), noise and residual distortion made a tone next to an edge fail
#: both gates window after window (theta_det 3.5 at 5.007 Hz, campaigns/band-identification.toml);
#: 2 % lets one of them accept it (worst theta_det over the liquid band 0.91).
GATE_MARGIN = 0.02
#: Selective rule: widening of the gate beyond the band's outer edges (no neighbour bin there).
OUTER_GATE_MARGIN = 0.1
#: Selective rule: the gate's lag is ``round(N / gate_divisor)``, by default this divisor
#: (``dft_gate_divisor`` of the FDD file, in [6, 20]: then 5 L < N leaves gate terms in the
#: first window and 2 pi upper L Ts < pi keeps the gate monotonic over the bin, for N >= 16).
GATE_LAG_DIVISOR = 6.0
#: Selective rule: smallest oscillation (in A_id) whose band-passed energy opens the gate.
GATE_MIN_AMPLITUDE = 0.05
#: Identification rules: the paper's (any bin over its threshold) and the frequency-selective one.
IDENTIFICATION_RULES = ("selective", "paper")
#: Selective rule: the largest edge deferral delta (``dft_edge_deferral``), relative to the bin's
#: lower edge; beyond a quarter of the bin the deferral would reach its centre.
MAX_DEFERRAL = 0.25
#: Selective rule: the largest clear-dominance factor (``dft_first_clear``, item 9).
MAX_FIRST_CLEAR = 10.0
#: Selective rule: how two neighbouring bins that pass at the same step are told apart
#: (``dft_neighbour_rule``): ``"ratio"`` (the larger ``|Y'|/J_th,freq`` wins, as any other
#: bins) or ``"gate"`` (the lower bin's frequency gate decides on which side of the shared
#: edge the oscillation lies; module docstring).
NEIGHBOUR_RULES = ("ratio", "gate")
#: Selective rule: the signal the lower-bin dominance test reads (``dft_dominance_signal``):
#: ``"residual"`` (r_id, the rule before) or ``"residual_or_rod"`` (a bin passes if it dominates
#: the lower bins in r_id or in the measured rod position y; module docstring).
DOMINANCE_SIGNALS = ("residual", "residual_or_rod")


class DftGrid(NamedTuple):
    """Frequency grid of the DFT bank (eq. 19), M bins, highest frequency first.

    Attributes
    ----------
    freq_hz : ndarray, shape (M,)
        Bin centres f_l [Hz].
    n_samples : ndarray of int64, shape (M,)
        Window lengths N_l (N_1 = 2/(f_max Ts), doubling).
    lower_hz, upper_hz : ndarray, shape (M,)
        Bin edges [Hz]; ``upper_hz[l] == lower_hz[l-1]``.
    w_re, w_im : ndarray, shape (M,)
        ``W = exp(-j 2 pi f_l Ts)`` (eq. 20).
    wn_re, wn_im : ndarray, shape (M,)
        ``W^{-N_l}`` (the sliding-window correction; -1 + 0j for the bin centres).
    threshold_mm : ndarray, shape (M,)
        ``J_th,freq = A_id (N_l/2) J_n`` [mm].
    min_count : ndarray of int64, shape (M,)
        Samples a bin's current window must hold before it may identify,
        ``max(1, ceil(min_fill N_l))`` (1: the paper's partial sums, ``N_l``: full windows only).
    covered_min_hz : float
        Lowest covered frequency, ``lower_hz[-1]`` [Hz] (may exceed f_min unless ``strict``).
    ts_s : float
        Sampling period [s].
    selective : bool
        The frequency-selective rule (``identification = "selective"``) instead of the paper's.
    lag : ndarray of int64, shape (M,)
        Selective rule: the lag ``L_l = max(1, round(N_l/6))`` of the frequency gate.
    gate_lo, gate_hi : ndarray, shape (M,)
        Selective rule: ``2 cos(2 pi lower_l L_l Ts)`` and ``2 cos(2 pi upper_l L_l Ts)``, the
        gate's bounds on ``P/Q`` (bin l accepts ``gate_hi Q <= P <= gate_lo Q``).
    gate_qmin : ndarray, shape (M,)
        Selective rule: the smallest mean gate energy ``Q / n_terms`` that opens the gate,
        ``(GATE_MIN_AMPLITUDE A_id G_min)^2 / 2`` with ``G_min`` the smallest gain of the
        box-sum + second-difference filter over the bin.
    cy_re, cy_im : ndarray, shape (M,)
        ``C_Y = sum_{i<N} W^i``: the window's response to a unit constant, subtracted with the
        window mean (selective rule).
    neighbour_gate : bool
        Selective rule: two neighbouring bins passing at the same step are told apart by the
        lower bin's gate (``dft_neighbour_rule = "gate"``) instead of by their ratios.
    edge_hi : ndarray, shape (M,)
        Selective rule: ``2 cos(2 pi upper_l L_l Ts)``, the bound on ``P/Q`` at the bin's own
        upper edge (not widened): ``P < edge_hi Q`` puts the gate's frequency above it.
    deferral : float
        Selective rule: the edge deferral delta (``dft_edge_deferral``; 0: none).
    defer_lo : ndarray, shape (M,)
        Selective rule: ``2 cos(2 pi lower_l (1 + delta) L_l Ts)``: ``P >= defer_lo Q`` puts the
        gate's frequency less than delta above the bin's lower edge (unused for the last bin).
    dominance_rod : bool
        Selective rule: a bin passes the dominance test if it passes it on r_id or on the
        measured rod position y (``dft_dominance_signal = "residual_or_rod"``) instead of on
        r_id alone; the bank then needs y.
    rod_veto : float
        Selective rule: the rod veto factor k (``dft_rod_veto``; 0: no veto; only with
        ``dominance_rod``): a candidate is dropped where y's gate fails and ``1 - rho_y^2 <
        k (1 - rho_r^2)`` (module docstring, item 7).
    rod_veto_misfit : float
        Selective rule: ... and ``1 - rho_y^2 < rod_veto_misfit`` (``dft_rod_veto_misfit``).
    hop : int
        Selective rule: windows per N (``dft_hop``, item 8 of the module docstring): bin l
        judges the windows ``[i N_l/hop, i N_l/hop + N_l)`` after the bank start, as ``hop``
        staggered restart windows (the bank's columns ``l hop + s``, :func:`bank_columns`);
        1: the restart window alone.
    first_deferral : float
        Selective rule: the first-window deferral delta_1 (``dft_first_deferral``; 0: none).
    defer1_lo : ndarray, shape (M,)
        Selective rule: ``2 cos(2 pi lower_l (1 + delta_1) L_l Ts)`` (as ``defer_lo``).
    first_clear : float
        Selective rule: the clear-dominance factor kappa of item 9 (``dft_first_clear``; 0:
        none): a candidate whose mean-removed window magnitude is at least kappa times every
        lower bin's partial one (on r_id, or on y with ``dominance_rod``) is not held by the
        first-window deferral.
    rod_rescue : float
        Selective rule: the rod rescue factor k_r of item 10 (``dft_rod_rescue``; 0: none;
        only with ``rod_veto``): a full window whose r_id gate fails passes the gate where
        y's gate passes and ``1 - rho_y^2 < k_r (1 - rho_r^2)``.
    first_deferral_rod : float
        Selective rule: delta_y of item 10 (``dft_first_deferral_rod``; 0: none; only with
        ``rod_veto`` and ``first_deferral``): the first-window deferral also holds a candidate
        whose gate on y reads the frequency less than delta_y above the lower edge.
    defer1y_lo : ndarray, shape (M,)
        Selective rule: ``2 cos(2 pi lower_l (1 + delta_y) L_l Ts)`` (as ``defer1_lo``).
    """

    freq_hz: np.ndarray
    n_samples: np.ndarray
    lower_hz: np.ndarray
    upper_hz: np.ndarray
    w_re: np.ndarray
    w_im: np.ndarray
    wn_re: np.ndarray
    wn_im: np.ndarray
    threshold_mm: np.ndarray
    min_count: np.ndarray
    covered_min_hz: float
    ts_s: float
    selective: bool = False
    lag: np.ndarray | None = None
    gate_lo: np.ndarray | None = None
    gate_hi: np.ndarray | None = None
    gate_qmin: np.ndarray | None = None
    dominance: float = 0.0
    inv_re: np.ndarray | None = None
    inv_im: np.ndarray | None = None
    cy_re: np.ndarray | None = None
    cy_im: np.ndarray | None = None
    dominance_confirmed: float = 0.0
    neighbour_gate: bool = False
    edge_hi: np.ndarray | None = None
    deferral: float = 0.0
    defer_lo: np.ndarray | None = None
    dominance_rod: bool = False
    rod_veto: float = 0.0
    rod_veto_misfit: float = 1.0
    hop: int = 1
    first_deferral: float = 0.0
    defer1_lo: np.ndarray | None = None
    first_clear: float = 0.0
    rod_rescue: float = 0.0
    first_deferral_rod: float = 0.0
    defer1y_lo: np.ndarray | None = None


def check_grid_inputs(
    f_min_hz: float,
    f_max_hz: float,
    ts_s: float,
    a_id_mm: float,
    j_n: float,
    *,
    strict: bool = False,
    source: str | None = None,
    prefix: str = "",
) -> tuple[int, int]:
    """Validate the inputs of :func:`dft_grid`; return ``(N_1, M)``.

    Raises
    ------
    RangeError
        Naming the offending key (``f_min_hz``, ``f_max_hz``, ``ts_s``, ``a_id_mm``, ``j_n``,
        with ``prefix``): non-positive or non-finite values, ``f_min >= f_max``, ``f_max`` not
        below the Nyquist frequency ``1/(2 Ts)``, ``2/(f_max Ts)`` not an integer >= 2, or a
        longest window above :data:`MAX_SAMPLES`.
    """

    def err(key: str, msg: str) -> RangeError:
        return RangeError(msg, source=source, key=f"{prefix}{key}")

    for key, v in (
        ("f_min_hz", f_min_hz),
        ("f_max_hz", f_max_hz),
        ("ts_s", ts_s),
        ("a_id_mm", a_id_mm),
        ("j_n", j_n),
    ):
        if not (math.isfinite(v) and v > 0.0):
            raise err(key, f"expected a finite positive number, got {v!r}")
    if not f_min_hz < f_max_hz:
        raise err("f_min_hz", f"f_min_hz = {f_min_hz!r} must be below f_max_hz = {f_max_hz!r}")
    nyq = 0.5 / ts_s
    if not f_max_hz < nyq:
        raise err("f_max_hz", f"f_max_hz = {f_max_hz!r} must be below Nyquist 1/(2 Ts) = {nyq!r}")
    n1_real = 2.0 / (f_max_hz * ts_s)
    n1 = int(round(n1_real))
    if n1 < 2 or abs(n1_real - n1) > 1e-9 * n1_real:
        lo, hi = max(int(math.floor(n1_real)), 2), max(int(math.ceil(n1_real)), 2)
        alts = sorted({2.0 / (n * ts_s) for n in (lo, hi) if 2.0 / (n * ts_s) < nyq})
        raise err(
            "f_max_hz",
            f"2/(f_max_hz*ts_s) = {n1_real:.6g} must be an integer N_1 >= 2 (window of the top "
            f"bin = two periods of f_max); nearest admissible f_max_hz: "
            + ", ".join(f"{a:.10g}" for a in alts),
        )
    x = math.log2(f_max_hz / f_min_hz)
    m = max(1, int(math.ceil(x - 1e-9)) if strict else int(math.floor(x + 0.5)))
    if n1 * 2 ** (m - 1) > MAX_SAMPLES:
        raise err(
            "f_min_hz",
            f"f_min_hz = {f_min_hz!r} needs a window of {n1 * 2 ** (m - 1)} samples "
            f"(limit {MAX_SAMPLES})",
        )
    if not j_n <= 1.0:
        raise err("j_n", f"j_n = {j_n!r} must be <= 1 (normalised threshold)")
    return n1, m


def _check_rule_inputs(min_fill: float, identification: str, gate_divisor: float,
                       dominance: float, dominance_confirmed: float = 0.0,
                       neighbour_rule: str = "ratio", deferral: float = 0.0,
                       dominance_signal: str = "residual", rod_veto: float = 0.0,
                       rod_veto_misfit: float = 1.0, hop: int = 1,
                       first_deferral: float = 0.0, n1: int = 1,
                       first_clear: float = 0.0, rod_rescue: float = 0.0,
                       first_deferral_rod: float = 0.0) -> None:
    """Refuse an identification rule's inputs out of range (:func:`dft_grid`'s ``min_fill``,
    ``identification``, ``gate_divisor``, ``dominance``, ``dominance_confirmed``,
    ``neighbour_rule``, ``deferral``, ``dominance_signal``), in that order."""
    if not (math.isfinite(min_fill) and 0.0 <= min_fill <= 1.0):
        raise RangeError(f"min_fill = {min_fill!r} must lie in [0, 1]", key="min_fill")
    if identification not in IDENTIFICATION_RULES:
        raise RangeError(
            f"unknown identification rule {identification!r}, expected one of "
            f"{IDENTIFICATION_RULES}", key="identification",
        )
    if not (math.isfinite(gate_divisor) and 6.0 <= gate_divisor <= 20.0):
        raise RangeError(f"gate_divisor = {gate_divisor!r} must lie in [6, 20]",
                         key="dft_gate_divisor")
    if not (math.isfinite(dominance) and dominance >= 0.0):
        raise RangeError(f"dominance = {dominance!r} must be finite and >= 0",
                         key="dft_dominance")
    if not (math.isfinite(dominance_confirmed) and 0.0 <= dominance_confirmed <= dominance
            or dominance_confirmed == 0.0):
        raise RangeError(f"dominance_confirmed = {dominance_confirmed!r} must lie in [0, "
                         f"dominance = {dominance!r}]", key="dft_dominance_confirmed")
    if neighbour_rule not in NEIGHBOUR_RULES:
        raise RangeError(f"unknown neighbour rule {neighbour_rule!r}, expected one of "
                         f"{NEIGHBOUR_RULES}", key="dft_neighbour_rule")
    if not (math.isfinite(deferral) and 0.0 <= deferral <= MAX_DEFERRAL):
        raise RangeError(f"edge deferral = {deferral!r} must lie in [0, {MAX_DEFERRAL}] "
                         "(relative to the bin's lower edge)", key="dft_edge_deferral")
    if dominance_signal not in DOMINANCE_SIGNALS:
        raise RangeError(f"unknown dominance signal {dominance_signal!r}, expected one of "
                         f"{DOMINANCE_SIGNALS}", key="dft_dominance_signal")
    if not (math.isfinite(rod_veto) and 0.0 <= rod_veto <= 1.0):
        raise RangeError(f"rod veto = {rod_veto!r} must lie in [0, 1]", key="dft_rod_veto")
    if not (math.isfinite(rod_veto_misfit) and 1e-6 <= rod_veto_misfit <= 1.0):
        raise RangeError(f"rod veto misfit = {rod_veto_misfit!r} must lie in [1e-6, 1]",
                         key="dft_rod_veto_misfit")
    # (the paper's rule has no staggered windows: its grid ignores hop, as the dominance)
    if identification == "selective" and (int(hop) != hop or not 1 <= hop <= 20
                                          or n1 % int(hop)):
        raise RangeError(f"hop = {hop!r} must be an integer in [1, 20] that divides the top "
                         f"bin's window N_1 = {n1}", key="dft_hop")
    if not (math.isfinite(first_deferral) and 0.0 <= first_deferral <= MAX_DEFERRAL):
        raise RangeError(f"first-window deferral = {first_deferral!r} must lie in [0, "
                         f"{MAX_DEFERRAL}]", key="dft_first_deferral")
    if not (math.isfinite(first_clear) and 0.0 <= first_clear <= MAX_FIRST_CLEAR):
        raise RangeError(f"first-window clear-dominance factor = {first_clear!r} must lie in "
                         f"[0, {MAX_FIRST_CLEAR}]", key="dft_first_clear")
    if not (math.isfinite(rod_rescue) and 0.0 <= rod_rescue <= 1.0):
        raise RangeError(f"rod rescue = {rod_rescue!r} must lie in [0, 1]", key="dft_rod_rescue")
    if not (math.isfinite(first_deferral_rod) and 0.0 <= first_deferral_rod <= MAX_DEFERRAL):
        raise RangeError(f"first-window deferral on y = {first_deferral_rod!r} must lie in [0, "
                         f"{MAX_DEFERRAL}]", key="dft_first_deferral_rod")


def _grid_bins(n1: int, m: int, ts_s: float) -> tuple[np.ndarray, ...]:
    """The M bins of eq. (19), highest first: window lengths N_l = n1 2^l, band edges
    [f_lower, f_upper] = [1, 2]/(N_l Ts), centres 0.75 f_upper, their angle per sample
    omega Ts and per window omega N Ts.  Returns (n, lower, upper, freq, w, wn), each (M,)."""
    ell = np.arange(m)
    n = (n1 * 2**ell).astype(np.int64)
    upper = 2.0 / (n * ts_s)
    lower = 0.5 * upper
    freq = 0.75 * upper
    w = freq * (2.0 * np.pi * ts_s)
    wn = w * n  # = 3 pi for every centre, computed generally
    return n, lower, upper, freq, w, wn


def _gate_constants(lower: np.ndarray, upper: np.ndarray, lag: np.ndarray, ts_s: float,
                    a_id_mm: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The selective rule's frequency gate per bin: the bounds ``gate_lo``, ``gate_hi`` of
    P/Q at the gate's edges and the energy floor ``gate_qmin`` (arrays (M,)).

    The gate reaches GATE_MARGIN (relative) beyond both edges, as bin_of_frequency: a
    frequency on an edge belongs to both bins and is never rejected by round-off; the band's
    outer edges by OUTER_GATE_MARGIN.
    """
    gate_lower = lower * (1.0 - GATE_MARGIN)
    gate_upper = upper * (1.0 + GATE_MARGIN)
    gate_lower[-1] = lower[-1] * (1.0 - OUTER_GATE_MARGIN)  # the band's outer edges
    gate_upper[0] = upper[0] * (1.0 + OUTER_GATE_MARGIN)
    gate_lo = 2.0 * np.cos(2.0 * np.pi * gate_lower * lag * ts_s)
    gate_hi = 2.0 * np.cos(2.0 * np.pi * gate_upper * lag * ts_s)
    gate_qmin = 0.5 * (GATE_MIN_AMPLITUDE * a_id_mm * _gate_gain_min(lower, upper, lag, ts_s)) ** 2
    return gate_lo, gate_hi, gate_qmin


def dft_grid(
    f_min_hz: float,
    f_max_hz: float,
    ts_s: float,
    a_id_mm: float,
    j_n: float = 2.0 / math.pi,
    *,
    strict: bool = False,
    min_fill: float = 0.0,
    identification: str = "selective",
    gate_divisor: float = GATE_LAG_DIVISOR,
    dominance: float = 0.0,
    dominance_confirmed: float = 0.0,
    neighbour_rule: str = "ratio",
    deferral: float = 0.0,
    dominance_signal: str = "residual",
    rod_veto: float = 0.0,
    rod_veto_misfit: float = 1.0,
    hop: int = 1,
    first_deferral: float = 0.0,
    first_clear: float = 0.0,
    rod_rescue: float = 0.0,
    first_deferral_rod: float = 0.0,
) -> DftGrid:
    """Frequency grid of eq. (19) covering [f_min, f_max] (see the module docstring).

    Parameters
    ----------
    f_min_hz, f_max_hz
        Band to cover [Hz]; ``2/(f_max_hz ts_s)`` must be an integer.
    ts_s
        Sampling period [s].
    a_id_mm
        Smallest residual oscillation amplitude to identify [mm].
    j_n
        Normalised threshold (paper: 2/pi).
    strict
        ``False`` (paper): ``M = round(log2(f_max/f_min))``, the lowest covered frequency may
        lie slightly above f_min; ``True``: ``M = ceil(...)``, f_min is covered.
    min_fill
        Fraction of its window N a bin must have accumulated before it may identify, in
        [0, 1].  0 (default) is the paper's rule (any partial sum ``|Y_K|``, K << N); 1 allows
        full windows only.  Only for ``identification = "paper"``; the selective rule always
        decides on full windows.
    identification
        ``"selective"`` (default: mean-removed full windows and a frequency gate, see the
        module docstring) or ``"paper"`` (eq. 18-20 as printed, with ``min_fill``).
    gate_divisor
        Selective rule: the gate's lag ``L = max(1, round(N / gate_divisor))``, in [6, 20].
    dominance
        Selective rule: the factor lambda >= 0 of the lower-bin dominance test (module
        docstring); 0 (default) disables the test.
    dominance_confirmed
        Selective rule: the factor lambda_c in [0, lambda] of the dominance test for a bin one
        of whose earlier full windows passed (confirmed); 0 (default) waives the test there.
    neighbour_rule
        Selective rule: ``"ratio"`` (default) or ``"gate"``, how two neighbouring bins that
        pass at the same step are told apart (:data:`NEIGHBOUR_RULES`, module docstring).
    deferral
        Selective rule: the edge deferral delta in [0, :data:`MAX_DEFERRAL`] (module
        docstring); 0 (default) defers nothing.
    dominance_signal
        Selective rule: ``"residual"`` (default) or ``"residual_or_rod"``, the signal the
        dominance test reads (:data:`DOMINANCE_SIGNALS`, module docstring).
    rod_veto
        Selective rule: the rod veto factor k in [0, 1] (module docstring, item 7); 0
        (default) vetoes nothing.  It reads y, which the bank takes only with ``dominance >
        0`` and ``dominance_signal = "residual_or_rod"``: without them the grid's
        ``rod_veto`` is 0 (an FDD file that asks for both is refused by
        :func:`clearance.fdd.params.fdd_from_table`).
    rod_veto_misfit
        Selective rule: the rod veto acts only where ``1 - rho_y^2`` is below this value too,
        in [1e-6, 1] (1, default: no floor).
    hop
        Selective rule: windows per N (module docstring, item 8), an integer in [1, 20] that
        divides N_1; 1 (default): the restart window alone.
    first_deferral
        Selective rule: the first-window deferral in [0, :data:`MAX_DEFERRAL`] (item 8); 0
        (default) defers nothing.
    first_clear
        Selective rule: the clear-dominance factor in [0, :data:`MAX_FIRST_CLEAR`] that
        exempts a candidate from the first-window deferral (item 9); 0 (default) exempts
        nothing.  Acts only with ``first_deferral > 0`` and ``dominance > 0``.
    rod_rescue
        Selective rule: the rod rescue factor in [0, 1] (item 10); 0 (default) rescues
        nothing.  Acts only with the rod veto (``rod_veto > 0`` in the grid).
    first_deferral_rod
        Selective rule: delta_y in [0, :data:`MAX_DEFERRAL`] (item 10): the first-window
        deferral also reads y's gate, with this reach; 0 (default) reads r_id's alone.  Acts
        only with the rod veto and ``first_deferral > 0``.

    Returns
    -------
    DftGrid
        M bins, highest first.
    """
    n1, m = check_grid_inputs(f_min_hz, f_max_hz, ts_s, a_id_mm, j_n, strict=strict)
    _check_rule_inputs(min_fill, identification, gate_divisor, dominance, dominance_confirmed,
                       neighbour_rule, deferral, dominance_signal, rod_veto, rod_veto_misfit,
                       hop, first_deferral, n1, first_clear, rod_rescue, first_deferral_rod)
    return _grid(n1, m, ts_s, a_id_mm, j_n, min_fill, identification == "selective",
                 gate_divisor, dominance, dominance_confirmed, neighbour_rule == "gate",
                 deferral, dominance_signal == "residual_or_rod", rod_veto, rod_veto_misfit,
                 int(hop), first_deferral, first_clear, rod_rescue, first_deferral_rod)


def _grid(n1: int, m: int, ts_s: float, a_id_mm: float, j_n: float, min_fill: float,
          selective: bool, gate_divisor: float, dominance: float,
          dominance_confirmed: float, neighbour_gate: bool = False,
          deferral: float = 0.0, dominance_rod: bool = False,
          rod_veto: float = 0.0, rod_veto_misfit: float = 1.0, hop: int = 1,
          first_deferral: float = 0.0, first_clear: float = 0.0, rod_rescue: float = 0.0,
          first_deferral_rod: float = 0.0) -> DftGrid:
    """The :class:`DftGrid` of checked inputs (:func:`dft_grid`)."""
    n, lower, upper, freq, w, wn = _grid_bins(n1, m, ts_s)
    lag = np.maximum(1, np.round(n / gate_divisor)).astype(np.int64)
    gate_lo, gate_hi, gate_qmin = _gate_constants(lower, upper, lag, ts_s, a_id_mm)
    cy = _constant_response(w, n)
    inv = 1.0 / (1.0 - np.exp(-1j * w))  # 1/(1 - W): C_K = (1 - W^K)/(1 - W)
    veto_on = bool(dominance_rod) and selective and dominance > 0.0 and rod_veto > 0.0
    return DftGrid(
        freq_hz=freq,
        n_samples=n,
        lower_hz=lower,
        upper_hz=upper,
        w_re=np.cos(w),
        w_im=-np.sin(w),
        wn_re=np.cos(wn),
        wn_im=np.sin(wn),
        threshold_mm=a_id_mm * 0.5 * n * j_n,
        min_count=(n.copy() if selective
                   else np.maximum(1, np.ceil(min_fill * n - 1e-9)).astype(np.int64)),
        covered_min_hz=float(lower[-1]),
        ts_s=float(ts_s),
        selective=selective,
        lag=lag,
        gate_lo=gate_lo,
        gate_hi=gate_hi,
        gate_qmin=gate_qmin,
        cy_re=cy.real.copy(),
        cy_im=cy.imag.copy(),
        dominance=float(dominance) if selective else 0.0,
        dominance_confirmed=float(dominance_confirmed) if selective else 0.0,
        inv_re=inv.real.copy(),
        inv_im=inv.imag.copy(),
        neighbour_gate=bool(neighbour_gate) and selective,
        edge_hi=2.0 * np.cos(2.0 * np.pi * upper * lag * ts_s),
        deferral=float(deferral) if selective else 0.0,
        defer_lo=2.0 * np.cos(2.0 * np.pi * lower * (1.0 + deferral) * lag * ts_s),
        dominance_rod=bool(dominance_rod) and selective and dominance > 0.0,
        rod_veto=(float(rod_veto) if bool(dominance_rod) and selective and dominance > 0.0
                  else 0.0),
        rod_veto_misfit=float(rod_veto_misfit),
        hop=int(hop) if selective else 1,
        first_deferral=float(first_deferral) if selective else 0.0,
        defer1_lo=2.0 * np.cos(2.0 * np.pi * lower * (1.0 + first_deferral) * lag * ts_s),
        first_clear=(float(first_clear) if selective and first_deferral > 0.0
                     and dominance > 0.0 else 0.0),
        rod_rescue=float(rod_rescue) if veto_on else 0.0,
        first_deferral_rod=(float(first_deferral_rod) if veto_on and first_deferral > 0.0
                            else 0.0),
        defer1y_lo=2.0 * np.cos(2.0 * np.pi * lower * (1.0 + first_deferral_rod) * lag * ts_s),
    )


def gate_gain(f_hz: np.ndarray, lag: int, ts_s: float) -> np.ndarray:
    """Gain of the selective rule's gate filter at ``f_hz``: the sum of ``lag`` consecutive
    samples, then the second difference at lag ``lag``,
    ``|sin(pi f L Ts)/sin(pi f Ts)| 4 sin^2(pi f L Ts)``."""
    x = np.pi * np.asarray(f_hz, float) * ts_s
    return np.abs(np.sin(lag * x) / np.sin(x)) * 4.0 * np.sin(lag * x) ** 2


def _gate_gain_min(lower: np.ndarray, upper: np.ndarray, lag: np.ndarray, ts_s: float):
    return np.array([gate_gain(np.linspace(a, b, 257), int(L), ts_s).min()
                     for a, b, L in zip(lower, upper, lag)])


def _constant_response(w: np.ndarray, n: np.ndarray) -> np.ndarray:
    """``sum_{i<N} e^{-j w i}`` per bin (shape (M,)): the window's response to a unit constant."""
    return np.array([np.exp(-1j * wk * np.arange(nk)).sum() for wk, nk in zip(w, n)])


def bin_of_frequency(grid: DftGrid, f_hz: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Bins containing the frequencies ``f_hz`` (shape (B,)), from the grid's edges (eq. 19).

    Bin l holds ``lower_l <= f <= upper_l``, both edges widened by :data:`GATE_MARGIN`
    (relative), as the selective rule's gate: a frequency on an edge shared by two bins belongs
    to both.

    Returns
    -------
    lo_bin, hi_bin : ndarray of int64, shape (B,)
        The admissible bins (equal except on an edge; ``hi_bin`` is the lower-frequency one,
        i.e. the larger index); -1 for a frequency outside ``[covered_min_hz, f_max]`` or NaN.
    """
    f = np.atleast_1d(np.asarray(f_hz, float))
    lo = np.full(f.shape, -1, np.int64)
    hi = np.full(f.shape, -1, np.int64)
    tol = GATE_MARGIN
    for ell in range(len(grid.freq_hz) - 1, -1, -1):  # lowest bin first
        a, b = grid.lower_hz[ell], grid.upper_hz[ell]
        inside = (f >= a * (1 - tol)) & (f <= b * (1 + tol))
        hi = np.where(inside & (hi < 0), ell, hi)
        lo = np.where(inside, ell, lo)
    return lo, hi


def dft_grid_from_params(p: Any, *, strict: bool = False) -> DftGrid:
    """:func:`dft_grid` from an :class:`~clearance.fdd.params.FddParams` record
    (``min_fill`` = ``p.dft_min_fill``, ``identification`` = ``p.identification``)."""
    return dft_grid(
        p.f_min_hz, p.f_max_hz, p.ts_s, p.a_id_mm, p.j_n, strict=strict,
        min_fill=p.dft_min_fill, identification=p.identification,
        gate_divisor=p.dft_gate_divisor, dominance=p.dft_dominance,
        dominance_confirmed=getattr(p, "dft_dominance_confirmed", 0.0),
        neighbour_rule=getattr(p, "dft_neighbour_rule", "ratio"),
        deferral=getattr(p, "dft_edge_deferral", 0.0),
        dominance_signal=getattr(p, "dft_dominance_signal", "residual"),
        rod_veto=getattr(p, "dft_rod_veto", 0.0),
        rod_veto_misfit=getattr(p, "dft_rod_veto_misfit", 1.0),
        hop=getattr(p, "dft_hop", 1),
        first_deferral=getattr(p, "dft_first_deferral", 0.0),
        first_clear=getattr(p, "dft_first_clear", 0.0),
        rod_rescue=getattr(p, "dft_rod_rescue", 0.0),
        first_deferral_rod=getattr(p, "dft_first_deferral_rod", 0.0),
    )


class DftBankState(NamedTuple):
    """Mutable state of the DFT banks of B scenarios (arrays updated in place).

    Attributes
    ----------
    Y_re, Y_im : ndarray, shape (B, M)
        Partial DFT sums Y (eq. 18).
    s_re, s_im : ndarray, shape (B, M)
        Phase factor to apply to the *next* sample (``s = W^K`` after K samples).
    count : ndarray of int64, shape (B, M)
        Samples in the current window (restart: 1..N after an update; sliding: min(n, N)).
    active : ndarray of bool, shape (B,)
        Bank running (started, not yet identified).
    identified : ndarray of bool, shape (B,)
        OFC identified (class c = 1).
    id_step : ndarray of int64, shape (B,)
        ``step_index`` of the identification, -1 if none.
    id_bin : ndarray of int64, shape (B,)
        Bin of the identification (index into the grid), -1 if none.
    start_step : ndarray of int64, shape (B,)
        ``step_index`` at which the bank started (first ``start_mask``), -1 if not started.
    n_seen : ndarray of int64, shape (B,)
        Samples processed since the start.
    buf : ndarray, shape (B, N_max) (B, 2 N_max with ``grid.rod_veto``), (B, 0) for the paper's
        ``"restart"``
        Ring buffer of past residual samples (sliding) or of their running sums since the
        bank start (selective rule), sample ``i`` at ``i % N_max``; with ``grid.rod_veto`` the
        running sums of y follow at ``N_max + i % N_max``.
    aux : ndarray, shape (B, 8, M)
        Selective rule: the gate sums P (row 0) and Q (row 1), the window sum of r (row 2) and
        the number of gate terms (row 3) of the current window, whether one of the bin's full
        windows passed the amplitude and gate tests (row 4, the dominance test's confirmation),
        and, with ``grid.dominance_rod``, the DFT sum of the rod position y (rows 5, 6: real and
        imaginary part, same phasor as r's) and its window sum (row 7); with ``grid.rod_veto``
        the gate sums of y, P_y (row 8) and Q_y (row 9), and the sums S = sum (e_k +
        e_{k-2L})^2 of r (row 10) and of y (row 11).  Unused by the paper's rule.
    """

    Y_re: np.ndarray
    Y_im: np.ndarray
    s_re: np.ndarray
    s_im: np.ndarray
    count: np.ndarray
    active: np.ndarray
    identified: np.ndarray
    id_step: np.ndarray
    id_bin: np.ndarray
    start_step: np.ndarray
    n_seen: np.ndarray
    buf: np.ndarray
    aux: np.ndarray


def _lower_content(yr, yi, sr, si, sm, cnt, grid: DftGrid) -> np.ndarray:
    """The dominance test's reference of every bin l, shape (B', M): the largest
    ``rho_m^2 = |Y_m - mean_m C_K|^2 / (K_m/2)^2`` over the lower-frequency bins m > l whose
    current window is partial (``K_m < N_m``), with ``C_K = (1 - W^K)/(1 - W)`` from the
    phase factor ``s = W^K`` (after the update); 0 where there is none."""
    n_win = grid.n_samples[None, :]
    k = cnt.astype(float)
    mean = sm / np.maximum(k, 1.0)
    om_r = 1.0 - sr
    om_i = -si
    ck_r = om_r * grid.inv_re - om_i * grid.inv_im
    ck_i = om_r * grid.inv_im + om_i * grid.inv_re
    pr = yr - mean * ck_r
    pi_ = yi - mean * ck_i
    half = 0.5 * k
    rho2 = (pr * pr + pi_ * pi_) / (half * half)
    rho2 = np.where(cnt < n_win, rho2, 0.0)
    # the largest rho_m^2 over the bins below l (m > l): a reversed running maximum, shifted
    below = np.zeros_like(rho2)
    run = np.zeros(rho2.shape[0])
    for m in range(rho2.shape[1] - 1, -1, -1):
        below[:, m] = run
        run = np.maximum(run, rho2[:, m])
    return below


def _dominant(yr, yi, sr, si, sm, cnt, p2, grid: DftGrid, confirmed: np.ndarray,
              rod: np.ndarray | None = None) -> np.ndarray:
    """Lower-bin dominance test of the selective rule (module docstring), shape (B', M).

    Bin l passes if ``rho_l^2 >= lambda^2 rho_m^2`` (``lambda_c`` for a ``confirmed`` bin,
    (B', M) bool) for every lower-frequency bin m > l whose current window is partial
    (:func:`_lower_content`), ``rho_l^2 = |Y'_l|^2 / (N_l/2)^2`` (full, mean-removed).  With
    ``rod`` (B', 3, M: the DFT sum of the rod position y, real and imaginary, and its window
    sum; ``grid.dominance_rod``) a bin also passes where the same test holds on y (item 6 of
    the module docstring).
    """
    hn = 0.5 * grid.n_samples[None, :]
    lam2 = np.where(confirmed, grid.dominance_confirmed * grid.dominance_confirmed,
                    grid.dominance * grid.dominance)
    ok = p2 / (hn * hn) >= lam2 * _lower_content(yr, yi, sr, si, sm, cnt, grid)
    if rod is not None:
        gr, gi, gs = rod[:, 0], rod[:, 1], rod[:, 2]
        mean = gs / grid.n_samples[None, :]
        qr = gr - mean * grid.cy_re
        qi = gi - mean * grid.cy_im
        ok |= (qr * qr + qi * qi) / (hn * hn) >= lam2 * _lower_content(gr, gi, sr, si, gs,
                                                                      cnt, grid)
    return ok


def _check_window(window: str, grid: DftGrid | None = None) -> None:
    if window not in _WINDOWS:
        raise RangeError(
            f"unknown window policy {window!r}, expected one of {_WINDOWS}", key="window"
        )
    if grid is not None and grid.selective and window != "restart":
        raise RangeError(
            f"identification = \"selective\" needs window = \"restart\", got {window!r}",
            key="window",
        )


def dft_bank_init(n_batch: int, grid: DftGrid, window: str = "restart") -> DftBankState:
    """Idle DFT banks for ``n_batch`` scenarios (nothing started).

    Parameters
    ----------
    n_batch
        Number of scenarios B.
    grid
        Frequency grid (M bins).
    window
        ``"restart"`` or ``"sliding"`` (the latter allocates a (B, N_max) ring buffer).
    """
    _check_window(window, grid)
    b, m = int(n_batch), len(grid.freq_hz) * grid.hop
    n_buf = int(grid.n_samples.max()) if (window == "sliding" or grid.selective) else 0
    if grid.rod_veto > 0.0:
        n_buf *= 2  # the running sums of y after those of r
    return DftBankState(
        Y_re=np.zeros((b, m)),
        Y_im=np.zeros((b, m)),
        s_re=np.ones((b, m)),
        s_im=np.zeros((b, m)),
        count=np.broadcast_to(-bank_columns(grid)[1], (b, m)).copy(),
        active=np.zeros(b, dtype=bool),
        identified=np.zeros(b, dtype=bool),
        id_step=np.full(b, -1, dtype=np.int64),
        id_bin=np.full(b, -1, dtype=np.int64),
        start_step=np.full(b, -1, dtype=np.int64),
        n_seen=np.zeros(b, dtype=np.int64),
        buf=np.zeros((b, n_buf)),
        aux=_aux_init(b, m),
    )


#: Rows of :attr:`DftBankState.aux` (see there).
AUX_ROWS = 12


def _aux_init(b: int, m: int) -> np.ndarray:
    return np.zeros((b, AUX_ROWS, m))


def dft_bank_update(
    state: DftBankState,
    r: np.ndarray,
    start_mask: np.ndarray,
    step_index: int,
    grid: DftGrid,
    window: str = "restart",
    rod: np.ndarray | None = None,
) -> np.ndarray:
    """Advance the DFT banks by one sample, in place (eq. 18, 20).

    Parameters
    ----------
    state
        Bank state from :func:`dft_bank_init` (same ``window``).
    r : array_like, shape (B,)
        Residual samples r_n [mm].
    start_mask : array_like of bool, shape (B,)
        Start condition (decision i_n of eq. 14); only its first true value per scenario
        matters.  The sample ``r_n`` of the start step is the first sample of the window.
    step_index
        Time index n, recorded in ``start_step`` / ``id_step``.
    grid
        Frequency grid.
    window
        ``"restart"`` or ``"sliding"``.
    rod : array_like, shape (B,), optional
        Measured rod positions y_n [mm], read by the dominance test of
        ``grid.dominance_rod`` (required there, ignored otherwise).

    Returns
    -------
    ndarray of bool, shape (B,)
        Scenarios identified at this step.
    """
    _check_window(window, grid)
    b = state.active.shape[0]
    if grid.dominance_rod and rod is None:
        raise RangeError("dft_dominance_signal = \"residual_or_rod\" needs the rod position y "
                         "in every update", key="dft_dominance_signal")
    r = np.broadcast_to(np.asarray(r, dtype=float), (b,))
    rod = None if not grid.dominance_rod else np.broadcast_to(np.asarray(rod, float), (b,))
    start_mask = np.broadcast_to(np.asarray(start_mask, dtype=bool), (b,))
    newly = np.zeros(b, dtype=bool)
    _start_banks(state, start_mask, step_index, grid)
    if grid.hop > 1:
        return _hop_update(state, r, rod, newly, step_index, grid)
    idx = np.flatnonzero(state.active)
    if idx.size == 0:
        return newly
    yr, yi = state.Y_re[idx], state.Y_im[idx]
    sr, si = state.s_re[idx], state.s_im[idx]
    n = state.n_seen[idx]
    aux = None
    if window == "restart":
        cnt, aux = _restart_window_step(state, idx, r, yr, yi, sr, si, n, grid, rod)
    else:
        cnt = _sliding_window_step(state, idx, r, yr, yi, sr, si, n, grid)

    # s <- W s (eq. 20)
    sr, si = sr * grid.w_re - si * grid.w_im, sr * grid.w_im + si * grid.w_re
    if window == "sliding":
        inv = 1.0 / np.hypot(sr, si)
        sr *= inv
        si *= inv

    state.Y_re[idx], state.Y_im[idx] = yr, yi
    state.s_re[idx], state.s_im[idx] = sr, si
    state.count[idx] = cnt
    state.n_seen[idx] = n + 1

    if grid.selective:
        ratio = _selective_ratios(state, idx, yr, yi, sr, si, cnt, aux, grid)
    else:
        ratio = (yr * yr + yi * yi) / (grid.threshold_mm * grid.threshold_mm)
        ratio = np.where(cnt >= grid.min_count, ratio, 0.0)
    return _identify(state, idx, ratio, newly, step_index)


def _identify(state: DftBankState, idx: np.ndarray, ratio: np.ndarray, newly: np.ndarray,
              step_index: int) -> np.ndarray:
    """Mark the banks ``idx`` with a bin over its threshold (``ratio`` (B', M) > 1) identified
    at ``step_index`` in the bin of the largest ratio; ``newly`` (B,) marks them too."""
    hit = (ratio > 1.0).any(axis=1)
    if hit.any():
        rows = idx[hit]
        state.identified[rows] = True
        state.active[rows] = False
        state.id_step[rows] = step_index
        state.id_bin[rows] = np.argmax(ratio[hit], axis=1)
        newly[rows] = True
    return newly


def _start_banks(state: DftBankState, start_mask: np.ndarray, step_index: int,
                 grid: DftGrid) -> None:
    """Start the banks whose start condition (eq. 14's decision) holds for the first time:
    reset their sums, phasors, counts (minus each column's offset, :func:`bank_columns`) and
    buffers, mark them active at ``step_index``."""
    start = start_mask & (state.start_step < 0)
    if start.any():
        rows = np.flatnonzero(start)
        state.Y_re[rows] = 0.0
        state.Y_im[rows] = 0.0
        state.s_re[rows] = 1.0
        state.s_im[rows] = 0.0
        state.count[rows] = -bank_columns(grid)[1]
        state.n_seen[rows] = 0
        state.buf[rows] = 0.0
        state.aux[rows] = _aux_init(rows.size, state.aux.shape[2])
        state.active[rows] = True
        state.start_step[rows] = step_index


def _restart_window_step(state: DftBankState, idx: np.ndarray, r: np.ndarray, yr: np.ndarray,
                         yi: np.ndarray, sr: np.ndarray, si: np.ndarray, n: np.ndarray,
                         grid: DftGrid, rod: np.ndarray | None = None
                         ) -> tuple[np.ndarray, np.ndarray | None]:
    """The restarting window's update (eq. 18) of the active banks ``idx``: a full window
    starts again, then ``r`` is added; ``yr``, ``yi``, ``sr``, ``si`` (B', M) in place.

    Returns the new counts (B', M) and, for the selective rule, the banks' updated rule state
    (B', AUX_ROWS, M: the gate sums P and Q, the window sum, the gate-term count, the
    confirmation flag, and with ``grid.dominance_rod`` the DFT and window sums of ``rod``),
    also written back into ``state`` with the running sums of ``buf``; else None.
    """
    n_win = grid.n_samples[None, :]
    rr = r[idx][:, None]
    cnt = state.count[idx]
    full = cnt >= n_win
    yr[full] = 0.0
    yi[full] = 0.0
    sr[full] = 1.0
    si[full] = 0.0
    cnt[full] = 0
    yr += rr * sr
    yi += rr * si
    cnt += 1
    if not grid.selective:
        return cnt, None
    aux = state.aux[idx]
    pp, qq, sm, nt = aux[:, 0], aux[:, 1], aux[:, 2], aux[:, 3]
    pp[full] = 0.0
    qq[full] = 0.0
    sm[full] = 0.0
    nt[full] = 0.0
    if grid.dominance_rod:  # y through the same window and phasor as r
        gr, gi, gs = aux[:, 5], aux[:, 6], aux[:, 7]
        gr[full] = 0.0
        gi[full] = 0.0
        gs[full] = 0.0
        ry = rod[idx][:, None]
        gr += ry * sr
        gi += ry * si
        gs += ry
    veto = grid.rod_veto > 0.0
    if veto:
        py_, qy_, sr_, sy_ = aux[:, 8], aux[:, 9], aux[:, 10], aux[:, 11]
        for a_ in (py_, qy_, sr_, sy_):
            a_[full] = 0.0
    # buf holds the running sum C_k = r_0 + ... + r_k since the bank start (and, with the
    # rod veto, that of y after it)
    n_buf = state.buf.shape[1] // 2 if veto else state.buf.shape[1]
    c_prev = np.where(n > 0, state.buf[idx, (n - 1) % n_buf], 0.0)
    c0 = c_prev + r[idx]
    if veto:
        cy0 = np.where(n > 0, state.buf[idx, n_buf + (n - 1) % n_buf], 0.0) + rod[idx]
    def differences(c_now, rows_, ns_, lag, offset):
        """e_k, e_{k-L}, e_{k-2L} of the running sums in ``buf`` from column ``offset``."""
        c1, c2, c3, c4, c5 = (state.buf[rows_, offset + (ns_ - k * lag) % n_buf]
                              for k in (1, 2, 3, 4, 5))
        return (((c_now - 3.0 * c1) + 3.0 * c2) - c3, ((c1 - 3.0 * c2) + 3.0 * c3) - c4,
                ((c2 - 3.0 * c3) + 3.0 * c4) - c5)

    for m_ in range(n_win.shape[1]):
        lag = int(grid.lag[m_])
        on = n >= 5 * lag
        if not on.any():
            continue
        rows_, ns_ = idx[on], n[on]
        e0, e1, e2 = differences(c0[on], rows_, ns_, lag, 0)
        pp[on, m_] += e1 * (e0 + e2)
        qq[on, m_] += e1 * e1
        nt[on, m_] += 1.0
        if veto:
            sr_[on, m_] += (e0 + e2) * (e0 + e2)
            f0, f1, f2 = differences(cy0[on], rows_, ns_, lag, n_buf)
            py_[on, m_] += f1 * (f0 + f2)
            qy_[on, m_] += f1 * f1
            sy_[on, m_] += (f0 + f2) * (f0 + f2)
    sm += rr
    state.aux[idx] = aux
    state.buf[idx, n % n_buf] = c0
    if veto:
        state.buf[idx, n_buf + n % n_buf] = cy0
    return cnt, aux


def _sliding_window_step(state: DftBankState, idx: np.ndarray, r: np.ndarray, yr: np.ndarray,
                         yi: np.ndarray, sr: np.ndarray, si: np.ndarray, n: np.ndarray,
                         grid: DftGrid) -> np.ndarray:
    """The sliding window's update (eq. 18) of the active banks ``idx``: ``r`` in, the sample
    N steps back out; ``yr``, ``yi`` (B', M) in place, ``r`` into the ring buffer.  Returns
    the samples in each window (B', M)."""
    n_win = grid.n_samples[None, :]
    rr = r[idx][:, None]
    if state.buf.shape[1] < int(grid.n_samples.max()):
        raise RangeError("bank state was not initialised for the sliding window", key="window")
    n_buf = state.buf.shape[1]
    old_pos = (n[:, None] - n_win) % n_buf
    r_old = state.buf[idx[:, None], old_pos] * (n[:, None] >= n_win)
    # phase of the leaving sample r_{n-N}: s_n W^{-N}
    so_r = sr * grid.wn_re - si * grid.wn_im
    so_i = sr * grid.wn_im + si * grid.wn_re
    yr += rr * sr - r_old * so_r
    yi += rr * si - r_old * so_i
    state.buf[idx, n % n_buf] = r[idx]
    return np.minimum(n[:, None] + 1, n_win)


def _full_windows(yr: np.ndarray, yi: np.ndarray, cnt: np.ndarray, aux: np.ndarray,
                  grid: DftGrid) -> tuple[np.ndarray, np.ndarray]:
    """The amplitude and gate tests of the selective rule per bin (or column), (B', M): the
    mean-removed ``|Y'|^2`` and its ratio to the squared threshold, 0 where the window is
    partial or the frequency gate fails (module docstring, items 1 and 2)."""
    pp, qq, sm, nt = aux[:, 0], aux[:, 1], aux[:, 2], aux[:, 3]
    n_win = grid.n_samples[None, :]
    mean = sm / n_win
    pr = yr - mean * grid.cy_re
    pi_ = yi - mean * grid.cy_im
    p2 = pr * pr + pi_ * pi_
    ratio = p2 / (grid.threshold_mm * grid.threshold_mm)
    gate = ((qq > grid.gate_qmin * nt) & (nt > 0.0) & (pp >= grid.gate_hi * qq)
            & (pp <= grid.gate_lo * qq))
    return p2, np.where((cnt >= n_win) & gate, ratio, 0.0)


def _selective_ratios(state: DftBankState, idx: np.ndarray, yr: np.ndarray, yi: np.ndarray,
                      sr: np.ndarray, si: np.ndarray, cnt: np.ndarray, aux: np.ndarray,
                      grid: DftGrid) -> np.ndarray:
    """The selective rule's rho^2 over the squared threshold per bin (B', M), after the
    update: the mean-removed full-window sum, 0 where the window is partial or the frequency
    gate (module docstring) fails, and where the lower-bin dominance test fails (with
    ``grid.dominance`` > 0; a bin that passed in an earlier window is confirmed)."""
    pp, qq, sm = aux[:, 0], aux[:, 1], aux[:, 2]
    p2, ratio = _full_windows(yr, yi, cnt, aux, grid)
    if grid.rod_veto > 0.0:
        ratio = np.where(_rod_veto(aux, grid), 0.0, ratio)
    if grid.rod_rescue > 0.0:
        ratio = _rescued(ratio, p2, cnt, aux, grid)
    passed = ratio > 1.0  # only full windows: ratio is 0 elsewhere
    if grid.dominance > 0.0 and passed.any():
        # a bin that passed in one of its earlier windows is confirmed: the dominance test
        # with lambda_c (0: none)
        prev = state.aux[idx, 4] > 0.5
        dom = _dominant(yr, yi, sr, si, sm, cnt, p2, grid, prev,
                        aux[:, 5:8] if grid.dominance_rod else None)
        state.aux[idx, 4] = (passed | prev).astype(float)
        ratio = np.where(dom, ratio, 0.0)
    if grid.deferral > 0.0:
        ratio = _deferred(ratio, pp, qq, cnt, grid)
    if grid.neighbour_gate:
        ratio = _neighbours(ratio, pp, qq, grid)
    return ratio


def _rod_veto(aux: np.ndarray, grid: DftGrid) -> np.ndarray:
    """The rod veto of the selective rule (``dft_rod_veto`` = k, module docstring item 7),
    shape (B', M): True where the frequency gate of the rod position y fails and y's gated
    window is the better single-sinusoid fit, ``1 - rho_y^2 < k (1 - rho_r^2)`` with
    ``rho^2 = P^2 / (Q S)``, evaluated as ``(Q_y S_y - P_y^2) Q_r S_r < k (Q_r S_r - P_r^2)
    Q_y S_y`` (no division; both sides >= 0 by Cauchy-Schwarz), and a good one, ``1 -
    rho_y^2 < grid.rod_veto_misfit``, as ``Q_y S_y - P_y^2 < misfit Q_y S_y``.  ``aux``
    (B', AUX_ROWS, M) after the update."""
    gate_y, misfit_y, qs_y, better = _rod_fit(aux, grid, grid.rod_veto)
    return ~gate_y & better & (misfit_y < grid.rod_veto_misfit * qs_y)


def _rod_fit(aux: np.ndarray, grid: DftGrid, k: float) -> tuple[np.ndarray, ...]:
    """y's gate and its fit against r_id's (items 7 and 10), each (B', M): whether y's gate
    passes, ``Q_y S_y - P_y^2`` (= (1 - rho_y^2) Q_y S_y), ``Q_y S_y``, and whether y is the
    better fit by the factor ``k``, ``(Q_y S_y - P_y^2) Q_r S_r < k (Q_r S_r - P_r^2) Q_y S_y``."""
    pp, qq, nt = aux[:, 0], aux[:, 1], aux[:, 3]
    py, qy, sr, sy = aux[:, 8], aux[:, 9], aux[:, 10], aux[:, 11]
    gate_y = ((qy > grid.gate_qmin * nt) & (nt > 0.0) & (py >= grid.gate_hi * qy)
              & (py <= grid.gate_lo * qy))
    qs_r = qq * sr
    qs_y = qy * sy
    misfit_y = qs_y - py * py
    return gate_y, misfit_y, qs_y, misfit_y * qs_r < k * (qs_r - pp * pp) * qs_y


def _rescued(ratio: np.ndarray, p2: np.ndarray, cnt: np.ndarray, aux: np.ndarray,
             grid: DftGrid) -> np.ndarray:
    """The rod rescue of the selective rule (``dft_rod_rescue`` = k_r, module docstring item
    10) on the candidates ``ratio`` (B', M) of :func:`_full_windows` after the rod veto: a
    full window whose r_id gate failed gets its amplitude ratio ``p2 / J_th,freq^2`` back
    where y's gate passes and y's gated window is the clearly better single-sinusoid fit,
    ``(Q_y S_y - P_y^2) Q_r S_r < k_r (Q_r S_r - P_r^2) Q_y S_y`` (:func:`_rod_fit`)."""
    gate_y, _, _, fit = _rod_fit(aux, grid, grid.rod_rescue)
    full = cnt >= grid.n_samples[None, :]
    amp = p2 / (grid.threshold_mm * grid.threshold_mm)
    return np.where(full & gate_y & fit, amp, ratio)


def _deferred(ratio: np.ndarray, pp: np.ndarray, qq: np.ndarray, cnt: np.ndarray,
              grid: DftGrid) -> np.ndarray:
    """The edge deferral of the selective rule (``dft_edge_deferral``, module docstring) on
    this step's candidates ``ratio`` (B', M): a candidate l < M - 1 whose gate sums put the
    frequency less than delta above its lower edge (``P_l >= defer_lo_l Q_l``) is dropped
    unless bin l + 1's window ends at this step too (``cnt`` (B', M) full)."""
    near = (ratio[:, :-1] > 1.0) & (pp[:, :-1] >= grid.defer_lo[None, :-1] * qq[:, :-1])
    wait = near & (cnt[:, 1:] < grid.n_samples[None, 1:])
    if not wait.any():
        return ratio
    out = ratio.copy()
    out[:, :-1] = np.where(wait, 0.0, out[:, :-1])
    return out


def _neighbours(ratio: np.ndarray, pp: np.ndarray, qq: np.ndarray, grid: DftGrid) -> np.ndarray:
    """The neighbour decision of the selective rule (``dft_neighbour_rule = "gate"``, module
    docstring) on this step's candidates ``ratio`` (B', M; > 1: the bin passed every test):
    where bins l and l+1 both pass, the lower bin's gate sums ``pp``, ``qq`` (B', M) decide,
    ``P_{l+1} < edge_hi_{l+1} Q_{l+1}`` (its frequency above the shared edge) for bin l, else
    bin l+1; the other one is dropped.  Every pair is judged on the candidates before any is
    dropped."""
    passed = ratio > 1.0
    both = passed[:, :-1] & passed[:, 1:]
    if not both.any():
        return ratio
    above = pp[:, 1:] < grid.edge_hi[None, 1:] * qq[:, 1:]
    out = ratio.copy()
    out[:, :-1] = np.where(both & ~above, 0.0, out[:, :-1])
    out[:, 1:] = np.where(both & above, 0.0, out[:, 1:])
    return out


def bank_columns(grid: DftGrid) -> tuple[DftGrid, np.ndarray]:
    """The bank's columns (item 8 of the module docstring): ``grid.hop`` staggered restart
    windows per bin, column ``l hop + s`` of bin l starting ``s N_l / hop`` samples after the
    bank start.

    Returns
    -------
    columns : DftGrid
        ``grid`` with every per-bin array repeated ``hop`` times (M hop columns); ``grid``
        itself for ``hop = 1``.
    offset : ndarray of int64, shape (M hop,)
        Samples after the bank start at which each column's first window starts (its count
        starts at ``-offset``).
    """
    d = int(grid.hop)
    n = np.asarray(grid.n_samples, np.int64)
    offset = (np.repeat(n // d, d) * np.tile(np.arange(d), n.size)).astype(np.int64)
    if d == 1:
        return grid, offset
    rep = {f: np.repeat(np.asarray(v), d) for f, v in grid._asdict().items()
           if isinstance(v, np.ndarray) and v.shape == n.shape}
    return grid._replace(**rep), offset


def _hop_update(state: DftBankState, r: np.ndarray, rod: np.ndarray | None,
                newly: np.ndarray, step_index: int, grid: DftGrid) -> np.ndarray:
    """:func:`dft_bank_update` with ``grid.hop > 1`` (item 8 of the module docstring): each
    column (:func:`bank_columns`) is a restart window of its bin, updated by
    :func:`_restart_window_step` once its count has reached 0 (before that it stays empty);
    the decision of :func:`_hop_ratios` is per bin."""
    idx = np.flatnonzero(state.active)
    if idx.size == 0:
        return newly
    cols, _ = bank_columns(grid)
    live = state.count[idx] >= 0
    yr, yi = state.Y_re[idx], state.Y_im[idx]
    sr, si = state.s_re[idx], state.s_im[idx]
    n = state.n_seen[idx]
    cnt, aux = _restart_window_step(state, idx, r, yr, yi, sr, si, n, cols, rod)
    sr, si = sr * cols.w_re - si * cols.w_im, sr * cols.w_im + si * cols.w_re
    # a column before its first window stays as it started: nothing summed, phasor 1
    yr = np.where(live, yr, 0.0)
    yi = np.where(live, yi, 0.0)
    sr = np.where(live, sr, 1.0)
    si = np.where(live, si, 0.0)
    aux = np.where(live[:, None, :], aux, 0.0)
    state.aux[idx] = aux
    state.Y_re[idx], state.Y_im[idx] = yr, yi
    state.s_re[idx], state.s_im[idx] = sr, si
    state.count[idx] = cnt
    state.n_seen[idx] = n + 1
    ratio = _hop_ratios(state, idx, yr, yi, sr, si, cnt, aux, cols, grid)
    return _identify(state, idx, ratio, newly, step_index)


def _hop_ratios(state: DftBankState, idx: np.ndarray, yr: np.ndarray, yi: np.ndarray,
                sr: np.ndarray, si: np.ndarray, cnt: np.ndarray, aux: np.ndarray,
                cols: DftGrid, grid: DftGrid) -> np.ndarray:
    """The selective rule's decision with staggered windows (item 8), per bin (B', M).

    Per column, the amplitude and gate tests and the rod veto of :func:`_selective_ratios`
    at a full window; per bin, the column whose window ends at this step (at most one) is
    the bin's candidate, and the dominance test reads for each lower bin its longest window
    still partial (none where one of its windows ends now: that bin is a candidate itself).
    A bin is confirmed once a window of any of its columns passed the amplitude and gate
    tests (row 4 of its first column).  The edge deferral and, with ``grid.first_deferral``,
    the first-window deferral (a candidate whose gate has fewer than N terms) wait for a
    window end of the bin below; then the neighbour decision on the candidates' gate sums."""
    d, M = grid.hop, len(grid.freq_hz)
    nb = idx.size
    n_win = cols.n_samples[None, :]
    pp, qq, sm, nt = aux[:, 0], aux[:, 1], aux[:, 2], aux[:, 3]
    p2, ratio_c = _full_windows(yr, yi, cnt, aux, cols)
    full = cnt >= n_win
    if cols.rod_veto > 0.0:
        ratio_c = np.where(_rod_veto(aux, cols), 0.0, ratio_c)
    if cols.rod_rescue > 0.0:
        ratio_c = _rescued(ratio_c, p2, cnt, aux, cols)
    full3 = full.reshape(nb, M, d)
    ends = full3.any(axis=2)  # a window of the bin ends at this step
    base = (np.arange(M) * d)[None, :]
    col = base + np.argmax(full3, axis=2)

    def at(a, c=col):
        return np.take_along_axis(a, c, axis=1)

    ratio = np.where(ends, at(ratio_c), 0.0)
    ppc, qqc, ntc = at(pp), at(qq), at(nt)
    passed = ratio > 1.0
    clear = None  # item 9: candidates the first-window deferral does not hold
    if grid.dominance > 0.0 and passed.any():
        first = state.aux[idx, 4][:, ::d] > 0.5
        # each lower bin's longest partial window (none where one of its windows ends now)
        part = np.where((cnt > 0) & (cnt < n_win), cnt, 0).reshape(nb, M, d)
        lp = base + np.argmax(part, axis=2)
        has = (part.max(axis=2) > 0) & ~ends

        def content(gr, gi, gs):
            k = at(cnt, lp).astype(float)
            mean_k = at(gs, lp) / np.maximum(k, 1.0)
            om_r = 1.0 - at(sr, lp)
            om_i = -at(si, lp)
            ck_r = om_r * grid.inv_re - om_i * grid.inv_im
            ck_i = om_r * grid.inv_im + om_i * grid.inv_re
            qr_ = at(gr, lp) - mean_k * ck_r
            qi_ = at(gi, lp) - mean_k * ck_i
            half = 0.5 * k
            rho2 = np.where(has, (qr_ * qr_ + qi_ * qi_) / (half * half), 0.0)
            below = np.zeros_like(rho2)
            run = np.zeros(nb)
            for m in range(M - 1, -1, -1):
                below[:, m] = run
                run = np.maximum(run, rho2[:, m])
            return below

        hn = 0.5 * grid.n_samples[None, :]
        lam2 = np.where(first, grid.dominance_confirmed * grid.dominance_confirmed,
                        grid.dominance * grid.dominance)
        own_r, below_r = at(p2) / (hn * hn), content(yr, yi, sm)
        ok = own_r >= lam2 * below_r
        k2 = grid.first_clear * grid.first_clear
        clear = own_r >= k2 * below_r if k2 > 0.0 else None
        if grid.dominance_rod:
            gr, gi, gs = aux[:, 5], aux[:, 6], aux[:, 7]
            mean_y = at(gs) / grid.n_samples[None, :]
            qr_ = at(gr) - mean_y * grid.cy_re
            qi_ = at(gi) - mean_y * grid.cy_im
            own_y, below_y = (qr_ * qr_ + qi_ * qi_) / (hn * hn), content(gr, gi, gs)
            ok |= own_y >= lam2 * below_y
            if clear is not None:
                clear |= own_y >= k2 * below_y
        flags = state.aux[idx, 4]
        flags[:, ::d] = (passed | first).astype(float)
        state.aux[idx, 4] = flags
        ratio = np.where(ok, ratio, 0.0)
    if grid.deferral > 0.0 or grid.first_deferral > 0.0:
        cand = ratio[:, :-1] > 1.0
        wait = np.zeros_like(cand)
        if grid.deferral > 0.0:
            wait |= cand & (ppc[:, :-1] >= grid.defer_lo[None, :-1] * qqc[:, :-1])
        if grid.first_deferral > 0.0:
            near = ppc[:, :-1] >= grid.defer1_lo[None, :-1] * qqc[:, :-1]
            if grid.first_deferral_rod > 0.0:  # item 10: or y's gate reads it there
                near |= (at(aux[:, 8])[:, :-1]
                         >= grid.defer1y_lo[None, :-1] * at(aux[:, 9])[:, :-1])
            few = cand & (ntc[:, :-1] < grid.n_samples[None, :-1]) & near
            if clear is not None:
                few &= ~clear[:, :-1]
            wait |= few
        wait &= ~ends[:, 1:]
        if wait.any():
            ratio = ratio.copy()
            ratio[:, :-1] = np.where(wait, 0.0, ratio[:, :-1])
    if grid.neighbour_gate:
        ratio = _neighbours(ratio, ppc, qqc, grid)
    return ratio
