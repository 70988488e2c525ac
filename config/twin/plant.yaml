# The twin's deposition plant, fitted by `arcloop twin calibrate` on the real bent-tube builds
# (rpi_bent_tube: open_loop_hot_model, closed_loop_cold_model, closed_loop_hot_model,
# cold_calibration). Keys: see arcloop/twin/plant.py PlantParams. Regenerate, do not edit.
cold_a: -0.4619
cold_b: 1.647
hot_a: -0.37
hot_b: 1.215
arc_power_w: 1000.0
tau_s: 913.9906423845675
hot_energy_j: 456441.73317430273
hotness_max: 3.0
initial_energy_j: 214330.80769600358
speed_exponent_offset: -0.003352420697236941
speed_ref_mm_s: 6.0
direction_log_gain: -0.04700426612150733
start_deficit: 0.9499999992402692
start_length_mm: 3.0
stop_excess: 6.587269076606338e-11
stop_length_mm: 3.0
reflow: 0.09723137579383467
standoff_loss_per_mm: 9.079175645544556e-17
standoff_nominal_mm: 15.0
standoff_limit_mm: 25.0
bead_noise_log_sigma: 0.08537472439262606
bead_noise_corr_mm: 6.0
samples_per_segment: 10
measurement:
  layer_sigma_mm: 0.04125740003803268
  smooth_sigma_mm: 0.14770649928360954
  smooth_corr_segments: 1.0
  white_sigma_mm: 0.07500604089443648
  start_bias_mm: 0.5843932269847434
  stop_bias_mm: 1.7568132387951099
  lag_mm: 0.4247951773327005
fit:
  data: /work/shared/data/rpi_bent_tube
  cold_calibration:
    a: -0.48371786252862153
    b: 1.6787727543306197
    pairs: 18
    robust_sigma_log: 0.07310388555237982
    outliers: 2
  fit:
    cost_rms_mm: 0.7985953184568991
    nfev: 20
    status: 2
    runs:
    - OH
    - CC
    - CH
    window_layers: 15
  noise_by_simulation:
    measurement_scale: 0.55
    bead_mm: 0.14339289516727347
    spread_twin:
      CC: 0.3766786608943862
      CH: 0.3705667581090696
    spread_real:
      CC: 0.356231199961268
      CH: 0.4131715034210092
  quality:
    OH:
      blocks:
      - layers: 2-10
        real_increment_mm: 1.8621765507830932
        twin_increment_mm: 1.8418113649289067
        real_spread_mm: 0.5408361718068545
        twin_spread_mm: 0.6891016355766185
      - layers: 11-30
        real_increment_mm: 1.6406180222343465
        twin_increment_mm: 1.6866813281615678
        real_spread_mm: 1.1783795195213758
        twin_spread_mm: 1.3287727151814548
      - layers: 31-60
        real_increment_mm: 1.5681496780820718
        twin_increment_mm: 1.5678560613436006
        real_spread_mm: 1.9156798760136273
        twin_spread_mm: 1.8257534347694604
      - layers: 61-105
        real_increment_mm: 1.540817816481757
        twin_increment_mm: 1.5085143450176388
        real_spread_mm: 3.2157844381066223
        twin_spread_mm: 3.013229787906838
      windowed_rms_mm: 0.8056318055813307
      free_replay_final_rmse_mm: 10.99333930435221
      real_final_rmse_mm: 10.548754638057787
    CC:
      blocks:
      - layers: 2-10
        real_increment_mm: 1.7663923395228083
        twin_increment_mm: 1.7451219473260737
        real_spread_mm: 0.4907832693940379
        twin_spread_mm: 0.5453342365549727
      - layers: 11-30
        real_increment_mm: 1.6428987061540994
        twin_increment_mm: 1.686653615798662
        real_spread_mm: 0.6398610480645515
        twin_spread_mm: 0.772745292190822
      - layers: 31-60
        real_increment_mm: 1.6746818679380076
        twin_increment_mm: 1.6701757298836493
        real_spread_mm: 0.55027270170247
        twin_spread_mm: 0.6134604194769302
      - layers: 61-105
        real_increment_mm: 1.6753271542194605
        twin_increment_mm: 1.678945229786447
        real_spread_mm: 0.39354649979926903
        twin_spread_mm: 0.5924588514902773
      windowed_rms_mm: 0.7561536116575377
      free_replay_final_rmse_mm: 3.3609627399621065
      real_final_rmse_mm: 1.1785880498945902
    CH:
      blocks:
      - layers: 2-10
        real_increment_mm: 1.8309401774089638
        twin_increment_mm: 1.8620023076909638
        real_spread_mm: 0.5987376740205503
        twin_spread_mm: 0.5069585598597092
      - layers: 11-30
        real_increment_mm: 1.60703794256053
        twin_increment_mm: 1.6828894102425451
        real_spread_mm: 0.8153953895097471
        twin_spread_mm: 0.6054891019437523
      - layers: 31-60
        real_increment_mm: 1.6981036954045012
        twin_increment_mm: 1.6928970578758598
        real_spread_mm: 0.530587967600212
        twin_spread_mm: 0.6864253717315927
      - layers: 61-105
        real_increment_mm: 1.6802813445763405
        twin_increment_mm: 1.6991504686153718
        real_spread_mm: 0.44334743742442634
        twin_spread_mm: 0.6350493625698559
      windowed_rms_mm: 0.8380722073547066
      free_replay_final_rmse_mm: 3.0384171070235464
      real_final_rmse_mm: 0.5653608274309849
  cross_validation:
    OH:
      trained_on:
      - CC
      - CH
      layers:
      - 10
      - 25
      - 50
      - 75
      - 105
      real:
      - 0.9908915683534639
      - 1.642304480798257
      - 3.2739184029015043
      - 6.045889622876369
      - 10.548754638057787
      replay:
      - 1.2726920050714545
      - 2.3808074417987033
      - 3.3179313107707444
      - 6.371306584659325
      - 11.682693098175053
      simulated_build:
      - 1.871392955886484
      - 2.7336411067296615
      - 2.9993082388750394
      - 5.9885142720104945
      - 11.308348584993757
      curve_rms_diff_replay_mm: 0.6082723477657233
      curve_rms_diff_sim_mm: 0.7292547411361578
    CC:
      trained_on:
      - OH
      - CH
      layers:
      - 10
      - 25
      - 50
      - 75
      - 105
      real:
      - 0.41196116124095744
      - 0.7000900501396041
      - 0.8050780774710778
      - 1.0014848670318577
      - 1.1785880498945902
      replay:
      - 0.6877730455375134
      - 0.9930257613626126
      - 1.91317388136309
      - 2.3969707284716284
      - 3.5029799358675624
      simulated_build:
      - 0.4635588486046626
      - 0.5798293891297049
      - 0.9419487019973354
      - 1.139235694650288
      - 1.3300214366892977
      curve_rms_diff_replay_mm: 1.1806074575900187
      curve_rms_diff_sim_mm: 0.26220638257827006
    CH:
      trained_on:
      - OH
      - CC
      layers:
      - 10
      - 25
      - 50
      - 75
      - 105
      real:
      - 0.6237911578661298
      - 0.6386449737388474
      - 0.5042181418521471
      - 0.6283446649686768
      - 0.5653608274309849
      replay:
      - 1.0115959037360946
      - 1.2848543119603586
      - 1.4861686908613443
      - 2.1590410089922387
      - 3.731140672541734
      simulated_build:
      - 0.2805724014884035
      - 0.3724195648946538
      - 0.4847795972682592
      - 0.6980437014535954
      - 0.7824398119148347
      curve_rms_diff_replay_mm: 1.430465038881183
      curve_rms_diff_sim_mm: 0.3942567708836242
