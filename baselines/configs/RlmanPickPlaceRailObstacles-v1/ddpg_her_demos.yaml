description: DDPG + HER with the 50 shipped demos and a quarter of the episodes started from demo states
algo: ddpg_her
env_id: RlmanPickPlaceRailObstacles-v1
label: ddpg_her_demos+reset25
seeds: [0, 1, 2, 3]
total_steps: 60000
demos: demos/RlmanPickPlaceRailObstacles-v1/scripted/trajectory.h5
demo_reset_prob: 0.25
