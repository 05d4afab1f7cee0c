# gfvla's engine defaults (EngineConfig); copy and edit. Unknown keys are refused.
window_s: 1.0          # sliding window, seconds
quantum_m: 0.01        # position quantum, metres
mi_threshold: 0.05     # hand-object MI (nats, summed over axes) for Coupled-Motion
ho_distance_m: 0.15    # hand-object reach d_th
oo_distance_m: 0.2     # object-object distance d_oo
trend_samples: 20      # "decreasing" judged over this many samples
trend_rule: majority   # majority | slope
window_mode: centered  # centered (offline) | causal (online)
planar: false          # x, y only
estimator: plugin      # plugin | miller_madow
smoothing_samples: 5   # moving average before quantization (1 = none)
deadband_m: 0.003      # hysteresis margin of the quantizer (0 = plain floor)
confirm_eoo_by_release: true
min_segment_s: 0.0
