# Goal-conditioned BC, BRAC and BRAC + DH on the point dataset with its own goals (issue 26, item 2):
# (output.txt was printed by this script with /tmp paths in place of datasets/ and runs/)
# python results/offline_goal_datasets/measure.py  (prints: algo, correction, dataset goals used,
# success per evaluation, success on 50 final episodes, seconds)
import sys, time
from dher.offline.generate import point_goal_dataset
from dher.offline.train import OfflineConfig, OfflineTrainer
p = point_goal_dataset('datasets/point-goals-200', episodes=200, seed=0)
for algo, corr, steps in [("bc", "her", 2000), ("brac", "her", 2000), ("brac", "decayed", 2000)]:
    t0 = time.time()
    cfg = OfflineConfig(dataset=str(p), algo=algo, goal_conditioned=True, correction=corr, steps=steps, bc_steps=500,
                        warm_start=500, eval_every=1000, eval_episodes=20, final_episodes=50, progress=False,
                        tensorboard=False, torch_threads=1, run_dir=f'runs/offline-goals-{algo}-{corr}-{time.time()}')
    tr = OfflineTrainer(cfg)
    tr.train(log=lambda *_: None)
    print(algo, corr, tr.dataset_goals, [round(h['success'], 2) for h in tr.history], tr.evaluate(50)['success'], round(time.time()-t0), flush=True)
    tr.close()
