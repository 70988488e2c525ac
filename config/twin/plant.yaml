# The twin's deposition plant, fitted by `arcloop twin calibrate` on the real bent-tube builds
# (rpi_bent_tube: open_loop_hot_model, closed_loop_cold_model, closed_loop_hot_model,
# cold_calibration). Keys: see arcloop/twin/plant.py PlantParams. Regenerate, do not edit.
cold_a: -0.4619
cold_b: 1.647
hot_a: -0.37
hot_b: 1.215
arc_power_w: 1000.0
tau_s: 1071.3793025491493
hot_energy_j: 1685099.735499992
hotness_max: 3.999945986664542
initial_energy_j: 208849.12779065006
speed_exponent_offset: 0.004334452301172481
speed_ref_mm_s: 6.0
direction_log_gain: -0.045115240890004335
start_deficit: 0.9499999999999998
start_length_mm: 3.0
stop_excess: 1.7522342375781025e-14
stop_length_mm: 3.0
reflow: 0.09419121742417663
standoff_loss_per_mm: 7.321262671044133e-19
standoff_nominal_mm: 15.0
standoff_limit_mm: 25.0
bead_noise_log_sigma: 0.0
bead_noise_corr_mm: 6.0
samples_per_segment: 10
measurement:
  layer_sigma_mm: 0.07501345461460487
  smooth_sigma_mm: 0.2685572714247446
  smooth_corr_segments: 1.0
  white_sigma_mm: 0.1363746198080663
  start_bias_mm: 0.6365088422831108
  stop_bias_mm: 1.7994558411847668
  lag_mm: 0.4235415474372099
fit:
  data: /work/shared/data/rpi_bent_tube
  cold_calibration:
    a: -0.48371786252862153
    b: 1.6787727543306197
    pairs: 18
    robust_sigma_log: 0.07310388555237982
    outliers: 2
  fit:
    cost_rms_mm: 0.8046694018529069
    nfev: 49
    status: 3
    runs:
    - OH
    - CC
    - CH
    window_layers: 15
  quality:
    OH:
      blocks:
      - layers: 2-10
        real_increment_mm: 1.8621765507830932
        twin_increment_mm: 1.841993471778543
        real_spread_mm: 0.5408361718068545
        twin_spread_mm: 0.6771955794835898
      - layers: 11-30
        real_increment_mm: 1.6406180222343465
        twin_increment_mm: 1.6864075047509743
        real_spread_mm: 1.1783795195213758
        twin_spread_mm: 1.312657559955921
      - layers: 31-60
        real_increment_mm: 1.5681496780820718
        twin_increment_mm: 1.5668051562802139
        real_spread_mm: 1.9156798760136273
        twin_spread_mm: 1.81145145148921
      - layers: 61-105
        real_increment_mm: 1.540817816481757
        twin_increment_mm: 1.5029409537151786
        real_spread_mm: 3.2157844381066223
        twin_spread_mm: 2.996817682346605
      windowed_rms_mm: 0.8209741138850708
      free_replay_final_rmse_mm: 11.240437573071734
      real_final_rmse_mm: 10.548754638057787
    CC:
      blocks:
      - layers: 2-10
        real_increment_mm: 1.7663923395228083
        twin_increment_mm: 1.7458190049807754
        real_spread_mm: 0.4907832693940379
        twin_spread_mm: 0.5490550018313295
      - layers: 11-30
        real_increment_mm: 1.6428987061540994
        twin_increment_mm: 1.6862903130780347
        real_spread_mm: 0.6398610480645515
        twin_spread_mm: 0.7832837230180557
      - layers: 31-60
        real_increment_mm: 1.6746818679380076
        twin_increment_mm: 1.6705915021578928
        real_spread_mm: 0.55027270170247
        twin_spread_mm: 0.621375307343301
      - layers: 61-105
        real_increment_mm: 1.6753271542194605
        twin_increment_mm: 1.6797010085191482
        real_spread_mm: 0.39354649979926903
        twin_spread_mm: 0.5996405310381155
      windowed_rms_mm: 0.7571647910946987
      free_replay_final_rmse_mm: 3.459265541983128
      real_final_rmse_mm: 1.1785880498945902
    CH:
      blocks:
      - layers: 2-10
        real_increment_mm: 1.8309401774089638
        twin_increment_mm: 1.8601812569758858
        real_spread_mm: 0.5987376740205503
        twin_spread_mm: 0.509899429411677
      - layers: 11-30
        real_increment_mm: 1.60703794256053
        twin_increment_mm: 1.6834113608459091
        real_spread_mm: 0.8153953895097471
        twin_spread_mm: 0.6179604112580136
      - layers: 31-60
        real_increment_mm: 1.6981036954045012
        twin_increment_mm: 1.6953147288564117
        real_spread_mm: 0.530587967600212
        twin_spread_mm: 0.6909285788409285
      - layers: 61-105
        real_increment_mm: 1.6802813445763405
        twin_increment_mm: 1.7013685671179186
        real_spread_mm: 0.44334743742442634
        twin_spread_mm: 0.6417298354715487
      windowed_rms_mm: 0.8397974219234758
      free_replay_final_rmse_mm: 3.222520342484348
      real_final_rmse_mm: 0.5653608274309849
