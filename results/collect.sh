# collect.sh SRC DST: a run's small records (text, and its actors' weights in actors.pt; no
# checkpoint, no events) into DST
set -e
src=$1; dst=$2; mkdir -p $dst/.hydra
for f in metrics.json evaluations.jsonl resolved_config.yaml status.json test_episodes.jsonl layout.json extensions.json; do [ -f $src/$f ] && cp $src/$f $dst/; done
for f in $src/evaluation*.json; do [ -f $f ] && cp $f $dst/; done  # every omniexp.evaluate output
for f in overrides.yaml config.yaml; do [ -f $src/.hydra/$f ] && cp $src/.hydra/$f $dst/.hydra/; done
# the actors' and the online critic's weights (a few hundred kB), so the summary can be
# evaluated on new episodes later
[ -f $src/checkpoints/last.pt ] && ${PYTHON:-python} -m omniexp.export $src --format actors --out $dst/actors.pt
true
