#!/bin/bash
# Regenerates liggghts_collisions.txt: restitution that LIGGGHTS 3.8 (model hertz tangential history)
# gives for head-on grain-grain and grain-wall collisions, the same collisions as collision_test.cpp.
# Columns: mode e v_in e_measured. Run from this folder: ./make_golden.sh
set -e
cd "$(dirname "$0")"
out=liggghts_collisions.txt
echo "# mode e v_in_m_s e_measured   (LIGGGHTS $(dpkg-query -W -f='${Version}' liggghts 2>/dev/null), in.collision)" > $out.tmp
for mode in pair wall; do
  for e in 0.95 0.5; do
    for v in 0.01 0.03 0.1 0.3 1 3; do
      # step: 1/2000 of the Hertz time; enough steps to cover the approach and the collision.
      dt=$(python3 -c "
import math
E=70e6/(2*(1-0.0625)); m=2500*math.pi/6*1e-9; ms,rs=(m/2,0.25e-3) if '$mode'=='pair' else (m,0.5e-3)
print('%.6e' % (2.8683*(ms*ms/(rs*E*E*$v))**0.2/2000))")
      gap=$(python3 -c "print(2.5e-5 if '$mode'=='pair' else 1e-5)")
      nsteps=$(python3 -c "print(int(($gap/$v + 3*2000*$dt)/$dt))")
      line=$(liggghts -in in.collision -var e $e -var v $v -var mode $mode -var dt $dt \
             -var nsteps $nsteps -log none -echo none | grep '^RESULT')
      python3 -c "
f='$line'.split(); a, b, c = float(f[1]), float(f[2]), float(f[3]); v=$v
em=(b-a)/v if '$mode'=='pair' else c/v
print('$mode $e $v %.6f' % em)" >> $out.tmp
    done
  done
done
mv $out.tmp $out
cat $out
