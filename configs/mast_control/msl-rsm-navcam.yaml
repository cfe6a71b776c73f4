name: msl-rsm-navcam
description: Remote Sensing Mast control error, measured (encoders at exposure) minus requested angles, from MSL Navcam flight
  labels; a measured alternative to the paper's 0.2 deg 1-sigma per axis.
provenance:
  source: 1561 labels under msl_navcam/ (read with pipeline.formats.pds3)
  data_set: MSL-M-NAVCAM-2-EDR-V1.0 (Maki 2013)
  written_by: pipeline.tools.labels.mast_control.write_control_errors
  date_utc: '2026-12-13T18:45:00Z'
  definition: 'error = wrap(ANGLE-MEASURED - ANGLE-REQUESTED), degrees. sigma_deg: the rms of the raw error (what an uncalibrated
    planner sees); bias_deg: its systematic part (elevation mean, azimuth mean per move direction); random_sigma_deg: what
    is left once the bias is modelled'
strings:
  NAV_LEFT_A:
    sigma_deg:
      azimuth: 0.2872574203621759
      elevation: 0.2373524271940201
    bias_deg:
      azimuth_moving_positive: -0.30308972931834677
      azimuth_moving_negative: -0.13200947599815058
      elevation: -0.23338564989767202
    random_sigma_deg:
      azimuth: 0.02215660086634724
      elevation: 0.043212418547610654
    azimuth:
      rms_deg: 0.2872574203621759
      max_abs_deg: 0.36841186226914147
      mean_deg: -0.2804800042099508
      std_deg: 0.06203057948719947
      n: 227
    elevation:
      rms_deg: 0.2373524271940201
      max_abs_deg: 0.25095551426730367
      mean_deg: -0.23338564989767202
      std_deg: 0.043212418547610654
      n: 227
    azimuth_by_move_direction_mean_deg:
      positive: -0.30308972931834677
      n_positive: 197
      negative: -0.13200947599815058
      n_negative: 30
    sols:
    - 26
    - 38
    - 41
    - 42
    - 45
    - 50
    - 55
    - 56
    - 60
    - 100
    - 121
    - 123
    - 130
    - 147
    - 163
    - 164
    - 2218
  NAV_LEFT_B:
    sigma_deg:
      azimuth: 0.2610038831558918
      elevation: 0.24384800341748272
    bias_deg:
      azimuth_moving_positive: -0.30272961940468346
      azimuth_moving_negative: -0.10882445739053892
      elevation: -0.24368277285113066
    random_sigma_deg:
      azimuth: 0.015070247189728188
      elevation: 0.008975242964785348
    azimuth:
      rms_deg: 0.2610038831558918
      max_abs_deg: 0.3558067907762563
      mean_deg: -0.24502321061936458
      std_deg: 0.08992582098726092
      n: 1334
    elevation:
      rms_deg: 0.24384800341748272
      max_abs_deg: 0.2532473454478179
      mean_deg: -0.24368277285113066
      std_deg: 0.008975242964785348
      n: 1334
    azimuth_by_move_direction_mean_deg:
      positive: -0.30272961940468346
      n_positive: 937
      negative: -0.10882445739053892
      n_negative: 397
    sols:
    - 340
    - 344
    - 377
    - 388
    - 438
    - 515
    - 527
    - 538
    - 547
    - 548
    - 555
    - 559
    - 568
    - 569
    - 574
    - 588
    - 603
    - 669
    - 688
    - 714
    - 733
    - 735
    - 794
    - 797
    - 960
    - 987
    - 995
