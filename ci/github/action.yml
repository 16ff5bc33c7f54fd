# A composite action: runs a quadpulley sweep as a CI gate, appends its summary to the job's
# step summary, and uploads the sweep's folder (junit.xml, report.html, runs/) as an artifact.
# quadpulley must be on PATH (see quadpulley.yml: `cargo install --locked --path .`).
# From another repository: `uses: OWNER/quadpulley/ci/github@REF`.
name: quadpulley sweep
description: Run a quadpulley sweep as a gate, with JUnit, step summary and artifact
inputs:
  sweep:
    description: The sweep file
    required: true
  out:
    description: The sweep's output folder
    default: out/sweep
  args:
    description: More arguments of `quadpulley sweep` (e.g. --jobs 2)
    default: ""
  artifact:
    description: The artifact's name
    default: quadpulley-sweep
outputs:
  exit-code:
    description: "quadpulley's exit code: 0 gate passed, 1 failed, 2 bad input, 3 internal"
    value: ${{ steps.sweep.outputs.exit-code }}
  junit:
    description: The JUnit file of the sweep
    value: ${{ steps.sweep.outputs.junit }}
runs:
  using: composite
  steps:
    - id: sweep
      name: Sweep
      shell: bash
      # inputs reach the script as variables, never pasted into it
      env:
        QP_SWEEP: ${{ inputs.sweep }}
        QP_OUT: ${{ inputs.out }}
        QP_ARGS: ${{ inputs.args }}
      run: |
        set +e
        quadpulley sweep "$QP_SWEEP" --out "$QP_OUT" --summary "$GITHUB_STEP_SUMMARY" $QP_ARGS
        code=$?
        echo "exit-code=$code" >> "$GITHUB_OUTPUT"
        echo "junit=$QP_OUT/junit.xml" >> "$GITHUB_OUTPUT"
        exit $code
    - name: Upload the sweep's outputs
      if: always()
      uses: actions/upload-artifact@v4
      with:
        name: ${{ inputs.artifact }}
        path: ${{ inputs.out }}
        if-no-files-found: warn
