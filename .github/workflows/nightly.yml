# Nightly: the paper preset end to end, then the regression report against the committed
# baseline. The run folder (without the rendered dataset) and the report are kept as an
# artifact whatever the outcome; the job fails when `bench compare` finds a regression.
name: nightly

on:
  schedule:
    - cron: "0 2 * * *"
  workflow_dispatch:

jobs:
  paper:
    runs-on: ubuntu-latest
    timeout-minutes: 360
    env:
      CARGO_TERM_COLOR: never
      RUN_DIR: results/nightly
    steps:
      - uses: actions/checkout@v4

      - uses: dtolnay/rust-toolchain@master
        with:
          toolchain: "1.95"

      - uses: actions/cache@v4
        with:
          path: |
            ~/.cargo/registry
            ~/.cargo/git
            target
          key: nightly-${{ runner.os }}-${{ hashFiles('Cargo.lock') }}

      - name: Build bench
        run: cargo build --release --bin bench

      - name: Paper preset
        run: cargo run --release --bin bench -- run --preset paper --out "$RUN_DIR"

      - name: Compare against results/baseline.json
        run: |
          set -o pipefail
          if [ ! -f results/baseline.json ]; then
            echo "::error::results/baseline.json is not committed yet; nothing to compare against"
            exit 1
          fi
          cargo run --release --bin bench -- compare results/baseline.json "$RUN_DIR/results.json" \
            | tee "$RUN_DIR/compare.md"
          cat "$RUN_DIR/compare.md" >> "$GITHUB_STEP_SUMMARY"

      - name: Keep the run folder and the report
        if: always()
        uses: actions/upload-artifact@v4
        with:
          name: nightly-paper-${{ github.run_id }}
          path: |
            ${{ env.RUN_DIR }}
            !${{ env.RUN_DIR }}/scenes
          if-no-files-found: warn
          retention-days: 30
