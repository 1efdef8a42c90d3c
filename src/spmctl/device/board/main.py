# Runs the SPM firmware at power-up (spm_app.run never returns while the board is powered).
import spm_app

spm_app.run()
