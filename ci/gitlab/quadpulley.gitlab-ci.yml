# A GitLab CI template: `include:` it or copy it into .gitlab-ci.yml. The sweep runs in
# `parallel:` shards (each reads CI_NODE_INDEX and CI_NODE_TOTAL through --shard-from-env); the
# merge job checks that the shards come from one plan, holds the gate and reports the JUnit.
variables:
  QUADPULLEY_SWEEP: worlds/sweeps/paper-figures.toml

stages:
  - sweep
  - merge

default:
  image: rust:1.90
  before_script:
    - cargo install --locked --path . --root .qp
    - export PATH="$PWD/.qp/bin:$PATH"

quadpulley-sweep:
  stage: sweep
  parallel: 4
  script:
    # exit 1 (this shard's gate) is left to the merge job; 2 and 3 are errors
    - quadpulley sweep "$QUADPULLEY_SWEEP" --shard-from-env --out "shard-$CI_NODE_INDEX" || [ $? -eq 1 ]
  artifacts:
    when: always
    paths:
      - shard-$CI_NODE_INDEX/

quadpulley-merge:
  stage: merge
  needs: [quadpulley-sweep]
  script:
    - quadpulley merge shard-*/ --out out/sweep --summary summary.md
  artifacts:
    when: always
    paths:
      - out/
      - summary.md
    reports:
      junit: out/sweep/junit.xml
