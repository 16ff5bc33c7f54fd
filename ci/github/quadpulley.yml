# A GitHub Actions workflow: copy to .github/workflows/quadpulley.yml. It installs quadpulley
# from this repository, runs the sweep as a gate (ci/github/action.yml), shows the gate in the
# job's summary and uploads the outputs; the JUnit file goes into the same artifact.
name: quadpulley
on:
  push:
  pull_request:
jobs:
  sweep:
    runs-on: ubuntu-latest
    steps:
      - uses: actions/checkout@v4
      - name: Install quadpulley
        run: cargo install --locked --path .
        env:
          # a binary for any x86-64 runner (the repository's config builds for the host CPU)
          RUSTFLAGS: -C target-cpu=x86-64
      - id: gate
        uses: ./ci/github
        with:
          sweep: worlds/sweeps/paper-figures.toml
          out: out/sweep
          args: --jobs 2
      - name: Check the JUnit file
        if: always()
        env:
          JUNIT: ${{ steps.gate.outputs.junit }}
        run: test -s "$JUNIT"
