# A hand-written teleoperation session of exp3 (drake-suture teleop exp3 --headless --input-script ...):
# fast speed; 4 cm along -y (the approach axis: the reach starts 4 cm back along it); relax the
# hand (R held) so that the guidance leads the jaws onto the optimizer's grasp z*; close; let go.
- {t: 0.1, press: KeyF}
- {t: 0.15, release: KeyF}
- {t: 0.2, press: KeyS}
- {t: 1.535, release: KeyS}
- {t: 1.6, press: KeyR}
- {t: 3.8, press: Space}
- {t: 3.85, release: Space}
- {t: 3.9, release: KeyR}
