#!/usr/bin/env bash
# The summaries and figures of this folder (docs/validation.md, "The rate and the radius"), from the
# statistics files of the validation folders and the paper campaign, and the four runs of stats/
# (R = 15 and 30 at s R 2.4e-3 and 4.8e-3, made to test the s R prediction, README.md); run from anywhere.
set -eu
cd "$(dirname "$0")/.."
S=../../scripts/rate_radius.py
python $S validation_R15_K8_shrunk/a0p08_rate?e-0[56]_stats.h5 \
    validation_R30_K20_shrunk/a0p08_rate1e-05_stats.h5 outlines_R30_K8_a0p08/a0p08_rate[24]e-05_shrunk_stats.h5 \
    outlines_R30_K8_a0p08/a0p08_rate5e-06_shrunk_stats.h5 \
    validation_R60_K20_shrunk/a0p08_rate?e-0[56]_stats.h5 validation_R60_K20_shrunk/a0p08_rate2p5e-06_stats.h5 \
    rate_radius/stats/R*_a0p08_rate*_shrunk_stats.h5 \
    --out rate_radius/a0p08_shrunk.json --plot rate_radius/a0p08_shrunk.png
python $S validation_R15_K8/a0p08_rate?e-0[56]_stats.h5 validation_R30_K20/a0p08_rate1e-05_stats.h5 \
    validation_R60_K20/a0p08_rate?e-0[56]_stats.h5 adhesion_R120_K20/a0p08_rate1e-05_stats.h5 \
    --out rate_radius/a0p08_rest.json --plot rate_radius/a0p08_rest.png
python $S paper_campaign/stats/paper_adhesion0.08_radius{30,90,120}_stats.h5 \
    validation_R60_K20_shrunk/a0p08_rate?e-0[56]_stats.h5 validation_R60_K20_shrunk/a0p08_rate2p5e-06_stats.h5 \
    --out rate_radius/a0p08_campaign.json --plot rate_radius/a0p08_campaign.png
python $S outlines_R30_K4_adhesion/a0p001_rate?e-05_shrunk_stats.h5 \
    validation_R60_K20_shrunk_a0p001/a0p001_rate?e-0[56]_stats.h5 \
    --out rate_radius/a0p001_shrunk.json --plot rate_radius/a0p001_shrunk.png
python $S outlines_R30_K8_a5/a5_rate?e-0[56]_shrunk_stats.h5 validation_R60_K20_shrunk/a5_rate?e-0[56]_stats.h5 \
    --out rate_radius/a5_shrunk.json --plot rate_radius/a5_shrunk.png
# the direct test (H100 and H200, 2026-12-25): the campaign's four radii at its rate 1e-5 and R = 60,
# 90, 120 at s R 3e-4 (scripts/rate_radius_campaign.toml, K = 75, 50, 50 on the campaign's lattices)
python $S paper_campaign/stats/paper_adhesion0.08_radius{30,60,90,120}_stats.h5 \
    rate_radius/campaign/stats/rate_radius_radius{60,90,120}_stats.h5 \
    --out rate_radius/a0p08_campaign_sR.json --plot rate_radius/a0p08_campaign_sR.png
# and their collapse (R = 30 from the campaign, K = 100; the others K = 75, 50, 50): provisional
shrinkwarp collapse paper_campaign/stats/paper_adhesion0.08_radius30_stats.h5 \
    rate_radius/campaign/stats/rate_radius_radius{60,90,120}_stats.h5 \
    -o rate_radius/campaign/collapse_sR3e-4_a0p08.json > rate_radius/campaign/collapse_sR3e-4_a0p08.txt
# adhesion 1: R = 15 (K = 16) at four rates and R = 30 (K = 8) at two (CPU, c_dt 0.2, 2026-12-25; their
# predictions, written before they ran, in stats/R*_a1_PREDICTION.md) with the campaign's R = 30, 60, 90 at 1e-5
python $S rate_radius/stats/R15_a1_rate*_stats.h5 rate_radius/stats/R30_a1_rate*_stats.h5 \
    paper_campaign/stats/paper_adhesion1_radius{30,60,90}_stats.h5 \
    --out rate_radius/a1.json --plot rate_radius/a1.png
