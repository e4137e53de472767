# Issue 18 item 6: the walking hierarchy at 4,096 worlds (one H200, 2026-12-21, thirty-fifth
# session, warm machine): the wheeled robot's default path (contact_nearest=4) as the baseline
# in the same call, then each legged robot with env.locomotion=legged (10 steps of its shipped
# walking policy per 5 Hz nav-step, 64x64 RGB-D camera, task both, 30 + 8 slots).
KS=4 WORLDS="[4096]" BENCH_S=90 LEGGED=4096 BUDGET=420 W=.whlrl bash experiments/device/call_env_nearest.sh
