<?xml version="1.0" encoding="UTF-8"?>

<net version="1.20" junctionLinkDetail="5" avoidOverlap="0" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="0.000,0.000" convBoundary="-124.000,-124.000,124.000,124.000" origBoundary="-124.000,-124.000,124.000,124.000" projParameter="!"/>

    <edge id=":r0_0" function="internal">
        <lane id=":r0_0_0" index="0" speed="25.000" length="9.778" width="4.000" shape="6.000,-30.719 6.345,-28.461 7.380,-26.473 9.104,-24.753 11.519,-23.302"/>
        <lane id=":r0_0_1" index="1" speed="25.000" length="15.632" width="4.000" shape="2.000,-30.719 2.579,-27.676 4.315,-24.690 7.209,-21.763 11.260,-18.893"/>
    </edge>
    <edge id=":r0_2" function="internal">
        <lane id=":r0_2_0" index="0" speed="25.000" length="9.778" width="4.000" shape="-11.519,-23.302 -9.104,-24.753 -7.380,-26.473 -6.345,-28.461 -6.000,-30.719"/>
    </edge>
    <edge id=":r0_3" function="internal">
        <lane id=":r0_3_0" index="0" speed="25.000" length="23.834" width="4.000" shape="-11.519,-23.302 -5.759,-25.363 -0.000,-26.050 5.759,-25.363 11.519,-23.302"/>
    </edge>
    <edge id=":r0_4" function="internal">
        <lane id=":r0_4_0" index="0" speed="25.000" length="4.964" width="4.000" shape="-11.260,-18.893 -7.209,-21.763"/>
    </edge>
    <edge id=":r0_5" function="internal">
        <lane id=":r0_5_0" index="0" speed="25.000" length="23.786" width="4.000" shape="-11.260,-18.893 -5.630,-21.484 0.000,-22.347 5.630,-21.484 11.260,-18.893"/>
    </edge>
    <edge id=":r0_6" function="internal">
        <lane id=":r0_6_0" index="0" speed="25.000" length="10.668" width="4.000" shape="-7.209,-21.763 -4.315,-24.690 -2.579,-27.676 -2.000,-30.719"/>
    </edge>
    <edge id=":r1_0" function="internal">
        <lane id=":r1_0_0" index="0" speed="25.000" length="9.778" width="4.000" shape="30.719,6.000 28.461,6.345 26.473,7.380 24.753,9.104 23.302,11.519"/>
        <lane id=":r1_0_1" index="1" speed="25.000" length="15.632" width="4.000" shape="30.719,2.000 27.676,2.579 24.690,4.315 21.763,7.209 18.893,11.260"/>
    </edge>
    <edge id=":r1_2" function="internal">
        <lane id=":r1_2_0" index="0" speed="25.000" length="9.778" width="4.000" shape="23.302,-11.519 24.753,-9.104 26.473,-7.380 28.461,-6.345 30.719,-6.000"/>
    </edge>
    <edge id=":r1_3" function="internal">
        <lane id=":r1_3_0" index="0" speed="25.000" length="23.834" width="4.000" shape="23.302,-11.519 25.363,-5.759 26.050,-0.000 25.363,5.759 23.302,11.519"/>
    </edge>
    <edge id=":r1_4" function="internal">
        <lane id=":r1_4_0" index="0" speed="25.000" length="4.964" width="4.000" shape="18.893,-11.260 21.763,-7.209"/>
    </edge>
    <edge id=":r1_5" function="internal">
        <lane id=":r1_5_0" index="0" speed="25.000" length="23.786" width="4.000" shape="18.893,-11.260 21.484,-5.630 22.347,0.000 21.484,5.630 18.893,11.260"/>
    </edge>
    <edge id=":r1_6" function="internal">
        <lane id=":r1_6_0" index="0" speed="25.000" length="10.668" width="4.000" shape="21.763,-7.209 24.690,-4.315 27.676,-2.579 30.719,-2.000"/>
    </edge>
    <edge id=":r2_0" function="internal">
        <lane id=":r2_0_0" index="0" speed="25.000" length="9.778" width="4.000" shape="-6.000,30.719 -6.345,28.461 -7.380,26.473 -9.104,24.753 -11.519,23.302"/>
        <lane id=":r2_0_1" index="1" speed="25.000" length="15.632" width="4.000" shape="-2.000,30.719 -2.579,27.676 -4.315,24.690 -7.209,21.763 -11.260,18.893"/>
    </edge>
    <edge id=":r2_2" function="internal">
        <lane id=":r2_2_0" index="0" speed="25.000" length="9.778" width="4.000" shape="11.519,23.302 9.104,24.753 7.380,26.473 6.345,28.461 6.000,30.719"/>
    </edge>
    <edge id=":r2_3" function="internal">
        <lane id=":r2_3_0" index="0" speed="25.000" length="23.834" width="4.000" shape="11.519,23.302 5.759,25.363 0.000,26.050 -5.759,25.363 -11.519,23.302"/>
    </edge>
    <edge id=":r2_4" function="internal">
        <lane id=":r2_4_0" index="0" speed="25.000" length="4.964" width="4.000" shape="11.260,18.893 7.209,21.763"/>
    </edge>
    <edge id=":r2_5" function="internal">
        <lane id=":r2_5_0" index="0" speed="25.000" length="23.786" width="4.000" shape="11.260,18.893 5.630,21.484 0.000,22.347 -5.630,21.484 -11.260,18.893"/>
    </edge>
    <edge id=":r2_6" function="internal">
        <lane id=":r2_6_0" index="0" speed="25.000" length="10.668" width="4.000" shape="7.209,21.763 4.315,24.690 2.579,27.676 2.000,30.719"/>
    </edge>
    <edge id=":r3_0" function="internal">
        <lane id=":r3_0_0" index="0" speed="25.000" length="9.778" width="4.000" shape="-23.302,11.519 -24.753,9.104 -26.473,7.380 -28.461,6.345 -30.719,6.000"/>
    </edge>
    <edge id=":r3_1" function="internal">
        <lane id=":r3_1_0" index="0" speed="25.000" length="23.834" width="4.000" shape="-23.302,11.519 -25.363,5.759 -26.050,0.000 -25.363,-5.759 -23.302,-11.519"/>
    </edge>
    <edge id=":r3_2" function="internal">
        <lane id=":r3_2_0" index="0" speed="25.000" length="4.964" width="4.000" shape="-18.893,11.260 -21.763,7.209"/>
    </edge>
    <edge id=":r3_3" function="internal">
        <lane id=":r3_3_0" index="0" speed="25.000" length="23.786" width="4.000" shape="-18.893,11.260 -21.484,5.630 -22.347,0.000 -21.484,-5.630 -18.893,-11.260"/>
    </edge>
    <edge id=":r3_6" function="internal">
        <lane id=":r3_6_0" index="0" speed="25.000" length="10.668" width="4.000" shape="-21.763,7.209 -24.690,4.315 -27.676,2.579 -30.719,2.000"/>
    </edge>
    <edge id=":r3_4" function="internal">
        <lane id=":r3_4_0" index="0" speed="25.000" length="9.778" width="4.000" shape="-30.719,-6.000 -28.461,-6.345 -26.473,-7.380 -24.753,-9.104 -23.302,-11.519"/>
        <lane id=":r3_4_1" index="1" speed="25.000" length="15.632" width="4.000" shape="-30.719,-2.000 -27.676,-2.579 -24.690,-4.315 -21.763,-7.209 -18.893,-11.260"/>
    </edge>

    <edge id="in0" from="end0" to="r0" priority="1">
        <lane id="in0_0" index="0" speed="25.000" length="93.281" width="4.000" shape="6.000,-124.000 6.000,-30.719"/>
        <lane id="in0_1" index="1" speed="25.000" length="93.281" width="4.000" shape="2.000,-124.000 2.000,-30.719"/>
    </edge>
    <edge id="in1" from="end1" to="r1" priority="1">
        <lane id="in1_0" index="0" speed="25.000" length="93.281" width="4.000" shape="124.000,6.000 30.719,6.000"/>
        <lane id="in1_1" index="1" speed="25.000" length="93.281" width="4.000" shape="124.000,2.000 30.719,2.000"/>
    </edge>
    <edge id="in2" from="end2" to="r2" priority="1">
        <lane id="in2_0" index="0" speed="25.000" length="93.281" width="4.000" shape="-6.000,124.000 -6.000,30.719"/>
        <lane id="in2_1" index="1" speed="25.000" length="93.281" width="4.000" shape="-2.000,124.000 -2.000,30.719"/>
    </edge>
    <edge id="in3" from="end3" to="r3" priority="1">
        <lane id="in3_0" index="0" speed="25.000" length="93.281" width="4.000" shape="-124.000,-6.000 -30.719,-6.000"/>
        <lane id="in3_1" index="1" speed="25.000" length="93.281" width="4.000" shape="-124.000,-2.000 -30.719,-2.000"/>
    </edge>
    <edge id="out0" from="r0" to="end0" priority="1">
        <lane id="out0_0" index="0" speed="25.000" length="93.281" width="4.000" shape="-6.000,-30.719 -6.000,-124.000"/>
        <lane id="out0_1" index="1" speed="25.000" length="93.281" width="4.000" shape="-2.000,-30.719 -2.000,-124.000"/>
    </edge>
    <edge id="out1" from="r1" to="end1" priority="1">
        <lane id="out1_0" index="0" speed="25.000" length="93.281" width="4.000" shape="30.719,-6.000 124.000,-6.000"/>
        <lane id="out1_1" index="1" speed="25.000" length="93.281" width="4.000" shape="30.719,-2.000 124.000,-2.000"/>
    </edge>
    <edge id="out2" from="r2" to="end2" priority="1">
        <lane id="out2_0" index="0" speed="25.000" length="93.281" width="4.000" shape="6.000,30.719 6.000,124.000"/>
        <lane id="out2_1" index="1" speed="25.000" length="93.281" width="4.000" shape="2.000,30.719 2.000,124.000"/>
    </edge>
    <edge id="out3" from="r3" to="end3" priority="1">
        <lane id="out3_0" index="0" speed="25.000" length="93.281" width="4.000" shape="-30.719,6.000 -124.000,6.000"/>
        <lane id="out3_1" index="1" speed="25.000" length="93.281" width="4.000" shape="-30.719,2.000 -124.000,2.000"/>
    </edge>
    <edge id="ring_m0" from="r0" to="r1" priority="2" spreadType="center" shape="0.000,-24.000 1.256,-23.967 2.509,-23.869 3.754,-23.705 4.990,-23.476 6.212,-23.182 7.416,-22.825 8.601,-22.406 9.762,-21.925 10.896,-21.384 12.000,-20.785 13.071,-20.128 14.107,-19.416 15.104,-18.652 16.059,-17.835 16.971,-16.971 17.835,-16.059 18.652,-15.104 19.416,-14.107 20.128,-13.071 20.785,-12.000 21.384,-10.896 21.925,-9.762 22.406,-8.601 22.825,-7.416 23.182,-6.212 23.476,-4.990 23.705,-3.754 23.869,-2.509 23.967,-1.256 24.000,0.000">
        <lane id="ring_m0_0" index="0" speed="25.000" length="13.937" width="4.000" shape="11.519,-23.302 11.804,-23.166 13.000,-22.517 14.161,-21.805 15.282,-21.034 16.363,-20.206 17.397,-19.321 18.385,-18.385 19.321,-17.397 20.206,-16.363 21.034,-15.282 21.805,-14.161 22.517,-13.000 23.166,-11.804 23.302,-11.519"/>
        <lane id="ring_m0_1" index="1" speed="25.000" length="13.937" width="4.000" shape="11.260,-18.893 11.981,-18.451 12.932,-17.798 13.845,-17.098 14.721,-16.349 15.557,-15.557 16.349,-14.721 17.098,-13.845 17.798,-12.932 18.451,-11.981 18.893,-11.260"/>
    </edge>
    <edge id="ring_m1" from="r1" to="r2" priority="2" spreadType="center" shape="24.000,0.000 23.967,1.256 23.869,2.509 23.705,3.754 23.476,4.990 23.182,6.212 22.825,7.416 22.406,8.601 21.925,9.762 21.384,10.896 20.785,12.000 20.128,13.071 19.416,14.107 18.652,15.104 17.835,16.059 16.971,16.971 16.059,17.835 15.104,18.652 14.107,19.416 13.071,20.128 12.000,20.785 10.896,21.384 9.762,21.925 8.601,22.406 7.416,22.825 6.212,23.182 4.990,23.476 3.754,23.705 2.509,23.869 1.256,23.967 0.000,24.000">
        <lane id="ring_m1_0" index="0" speed="25.000" length="13.937" width="4.000" shape="23.302,11.519 23.166,11.804 22.517,13.000 21.805,14.161 21.034,15.282 20.206,16.363 19.321,17.397 18.385,18.385 17.397,19.321 16.363,20.206 15.282,21.034 14.161,21.805 13.000,22.517 11.804,23.166 11.519,23.302"/>
        <lane id="ring_m1_1" index="1" speed="25.000" length="13.937" width="4.000" shape="18.893,11.260 18.451,11.981 17.798,12.932 17.098,13.845 16.349,14.721 15.557,15.557 14.721,16.349 13.845,17.098 12.932,17.798 11.981,18.451 11.260,18.893"/>
    </edge>
    <edge id="ring_m2" from="r2" to="r3" priority="2" spreadType="center" shape="0.000,24.000 -1.256,23.967 -2.509,23.869 -3.754,23.705 -4.990,23.476 -6.212,23.182 -7.416,22.825 -8.601,22.406 -9.762,21.925 -10.896,21.384 -12.000,20.785 -13.071,20.128 -14.107,19.416 -15.104,18.652 -16.059,17.835 -16.971,16.971 -17.835,16.059 -18.652,15.104 -19.416,14.107 -20.128,13.071 -20.785,12.000 -21.384,10.896 -21.925,9.762 -22.406,8.601 -22.825,7.416 -23.182,6.212 -23.476,4.990 -23.705,3.754 -23.869,2.509 -23.967,1.256 -24.000,0.000">
        <lane id="ring_m2_0" index="0" speed="25.000" length="13.937" width="4.000" shape="-11.519,23.302 -11.804,23.166 -13.000,22.517 -14.161,21.805 -15.282,21.034 -16.363,20.206 -17.397,19.321 -18.385,18.385 -19.321,17.397 -20.206,16.363 -21.034,15.282 -21.805,14.161 -22.517,13.000 -23.166,11.804 -23.302,11.519"/>
        <lane id="ring_m2_1" index="1" speed="25.000" length="13.937" width="4.000" shape="-11.260,18.893 -11.981,18.451 -12.932,17.798 -13.845,17.098 -14.721,16.349 -15.557,15.557 -16.349,14.721 -17.098,13.845 -17.798,12.932 -18.451,11.981 -18.893,11.260"/>
    </edge>
    <edge id="ring_m3" from="r3" to="r0" priority="2" spreadType="center" shape="-24.000,0.000 -23.967,-1.256 -23.869,-2.509 -23.705,-3.754 -23.476,-4.990 -23.182,-6.212 -22.825,-7.416 -22.406,-8.601 -21.925,-9.762 -21.384,-10.896 -20.785,-12.000 -20.128,-13.071 -19.416,-14.107 -18.652,-15.104 -17.835,-16.059 -16.971,-16.971 -16.059,-17.835 -15.104,-18.652 -14.107,-19.416 -13.071,-20.128 -12.000,-20.785 -10.896,-21.384 -9.762,-21.925 -8.601,-22.406 -7.416,-22.825 -6.212,-23.182 -4.990,-23.476 -3.754,-23.705 -2.509,-23.869 -1.256,-23.967 0.000,-24.000">
        <lane id="ring_m3_0" index="0" speed="25.000" length="13.937" width="4.000" shape="-23.302,-11.519 -23.166,-11.804 -22.517,-13.000 -21.805,-14.161 -21.034,-15.282 -20.206,-16.363 -19.321,-17.397 -18.385,-18.385 -17.397,-19.321 -16.363,-20.206 -15.282,-21.034 -14.161,-21.805 -13.000,-22.517 -11.804,-23.166 -11.519,-23.302"/>
        <lane id="ring_m3_1" index="1" speed="25.000" length="13.937" width="4.000" shape="-18.893,-11.260 -18.451,-11.981 -17.798,-12.932 -17.098,-13.845 -16.349,-14.721 -15.557,-15.557 -14.721,-16.349 -13.845,-17.098 -12.932,-17.798 -11.981,-18.451 -11.260,-18.893"/>
    </edge>

    <junction id="end0" type="dead_end" x="0.000" y="-124.000" incLanes="out0_0 out0_1" intLanes="" shape="0.000,-124.000 -8.000,-124.000 0.000,-124.000"/>
    <junction id="end1" type="dead_end" x="124.000" y="0.000" incLanes="out1_0 out1_1" intLanes="" shape="124.000,0.000 124.000,-8.000 124.000,0.000"/>
    <junction id="end2" type="dead_end" x="0.000" y="124.000" incLanes="out2_0 out2_1" intLanes="" shape="0.000,124.000 8.000,124.000 0.000,124.000"/>
    <junction id="end3" type="dead_end" x="-124.000" y="0.000" incLanes="out3_0 out3_1" intLanes="" shape="-124.000,0.000 -124.000,8.000 -124.000,0.000"/>
    <junction id="r0" type="priority" x="0.000" y="-24.000" incLanes="in0_0 in0_1 ring_m3_0 ring_m3_1" intLanes=":r0_0_0 :r0_0_1 :r0_2_0 :r0_3_0 :r0_6_0 :r0_5_0" shape="11.126,-16.613 11.645,-25.457 8.000,-30.719 -8.000,-30.719 -11.645,-25.457 -11.126,-16.613">
        <request index="0" response="001000" foes="001000" cont="0"/>
        <request index="1" response="101000" foes="101000" cont="0"/>
        <request index="2" response="000000" foes="000000" cont="0"/>
        <request index="3" response="000000" foes="010011" cont="0"/>
        <request index="4" response="001000" foes="001000" cont="1"/>
        <request index="5" response="000000" foes="000010" cont="0"/>
    </junction>
    <junction id="r1" type="priority" x="24.000" y="0.000" incLanes="in1_0 in1_1 ring_m0_0 ring_m0_1" intLanes=":r1_0_0 :r1_0_1 :r1_2_0 :r1_3_0 :r1_6_0 :r1_5_0" shape="30.719,8.000 30.719,-8.000 25.457,-11.645 16.613,-11.126 16.613,11.126 25.457,11.645">
        <request index="0" response="001000" foes="001000" cont="0"/>
        <request index="1" response="101000" foes="101000" cont="0"/>
        <request index="2" response="000000" foes="000000" cont="0"/>
        <request index="3" response="000000" foes="010011" cont="0"/>
        <request index="4" response="001000" foes="001000" cont="1"/>
        <request index="5" response="000000" foes="000010" cont="0"/>
    </junction>
    <junction id="r2" type="priority" x="0.000" y="24.000" incLanes="in2_0 in2_1 ring_m1_0 ring_m1_1" intLanes=":r2_0_0 :r2_0_1 :r2_2_0 :r2_3_0 :r2_6_0 :r2_5_0" shape="-8.000,30.719 8.000,30.719 11.645,25.457 11.126,16.613 -11.126,16.613 -11.645,25.457">
        <request index="0" response="001000" foes="001000" cont="0"/>
        <request index="1" response="101000" foes="101000" cont="0"/>
        <request index="2" response="000000" foes="000000" cont="0"/>
        <request index="3" response="000000" foes="010011" cont="0"/>
        <request index="4" response="001000" foes="001000" cont="1"/>
        <request index="5" response="000000" foes="000010" cont="0"/>
    </junction>
    <junction id="r3" type="priority" x="-24.000" y="0.000" incLanes="ring_m2_0 ring_m2_1 in3_0 in3_1" intLanes=":r3_0_0 :r3_1_0 :r3_6_0 :r3_3_0 :r3_4_0 :r3_4_1" shape="-25.457,11.645 -16.613,11.126 -16.613,-11.126 -25.457,-11.645 -30.719,-8.000 -30.719,8.000">
        <request index="0" response="000000" foes="000000" cont="0"/>
        <request index="1" response="000000" foes="110100" cont="0"/>
        <request index="2" response="000010" foes="000010" cont="1"/>
        <request index="3" response="000000" foes="100000" cont="0"/>
        <request index="4" response="000010" foes="000010" cont="0"/>
        <request index="5" response="001010" foes="001010" cont="0"/>
    </junction>

    <junction id=":r0_6_0" type="internal" x="-7.209" y="-21.763" incLanes=":r0_4_0 ring_m3_0" intLanes=":r0_3_0"/>
    <junction id=":r1_6_0" type="internal" x="21.763" y="-7.209" incLanes=":r1_4_0 ring_m0_0" intLanes=":r1_3_0"/>
    <junction id=":r2_6_0" type="internal" x="7.209" y="21.763" incLanes=":r2_4_0 ring_m1_0" intLanes=":r2_3_0"/>
    <junction id=":r3_6_0" type="internal" x="-21.763" y="7.209" incLanes=":r3_2_0 ring_m2_0" intLanes=":r3_1_0"/>

    <connection from="in0" to="ring_m0" fromLane="0" toLane="0" via=":r0_0_0" dir="r" state="m" visibility="9.000"/>
    <connection from="in0" to="ring_m0" fromLane="1" toLane="1" via=":r0_0_1" dir="r" state="m" visibility="9.000"/>
    <connection from="in1" to="ring_m1" fromLane="0" toLane="0" via=":r1_0_0" dir="r" state="m" visibility="9.000"/>
    <connection from="in1" to="ring_m1" fromLane="1" toLane="1" via=":r1_0_1" dir="r" state="m" visibility="9.000"/>
    <connection from="in2" to="ring_m2" fromLane="0" toLane="0" via=":r2_0_0" dir="r" state="m" visibility="9.000"/>
    <connection from="in2" to="ring_m2" fromLane="1" toLane="1" via=":r2_0_1" dir="r" state="m" visibility="9.000"/>
    <connection from="in3" to="ring_m3" fromLane="0" toLane="0" via=":r3_4_0" dir="r" state="m" visibility="9.000"/>
    <connection from="in3" to="ring_m3" fromLane="1" toLane="1" via=":r3_4_1" dir="r" state="m" visibility="9.000"/>
    <connection from="ring_m0" to="out1" fromLane="0" toLane="0" via=":r1_2_0" dir="r" state="M"/>
    <connection from="ring_m0" to="ring_m1" fromLane="0" toLane="0" via=":r1_3_0" dir="s" state="M"/>
    <connection from="ring_m0" to="out1" fromLane="1" toLane="1" via=":r1_4_0" dir="r" state="m"/>
    <connection from="ring_m0" to="ring_m1" fromLane="1" toLane="1" via=":r1_5_0" dir="s" state="M"/>
    <connection from="ring_m1" to="out2" fromLane="0" toLane="0" via=":r2_2_0" dir="r" state="M"/>
    <connection from="ring_m1" to="ring_m2" fromLane="0" toLane="0" via=":r2_3_0" dir="s" state="M"/>
    <connection from="ring_m1" to="out2" fromLane="1" toLane="1" via=":r2_4_0" dir="r" state="m"/>
    <connection from="ring_m1" to="ring_m2" fromLane="1" toLane="1" via=":r2_5_0" dir="s" state="M"/>
    <connection from="ring_m2" to="out3" fromLane="0" toLane="0" via=":r3_0_0" dir="r" state="M"/>
    <connection from="ring_m2" to="ring_m3" fromLane="0" toLane="0" via=":r3_1_0" dir="s" state="M"/>
    <connection from="ring_m2" to="out3" fromLane="1" toLane="1" via=":r3_2_0" dir="r" state="m"/>
    <connection from="ring_m2" to="ring_m3" fromLane="1" toLane="1" via=":r3_3_0" dir="s" state="M"/>
    <connection from="ring_m3" to="out0" fromLane="0" toLane="0" via=":r0_2_0" dir="r" state="M"/>
    <connection from="ring_m3" to="ring_m0" fromLane="0" toLane="0" via=":r0_3_0" dir="s" state="M"/>
    <connection from="ring_m3" to="out0" fromLane="1" toLane="1" via=":r0_4_0" dir="r" state="m"/>
    <connection from="ring_m3" to="ring_m0" fromLane="1" toLane="1" via=":r0_5_0" dir="s" state="M"/>

    <connection from=":r0_0" to="ring_m0" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":r0_0" to="ring_m0" fromLane="1" toLane="1" dir="r" state="M"/>
    <connection from=":r0_2" to="out0" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":r0_3" to="ring_m0" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":r0_4" to="out0" fromLane="0" toLane="1" via=":r0_6_0" dir="r" state="m"/>
    <connection from=":r0_6" to="out0" fromLane="0" toLane="1" dir="r" state="M"/>
    <connection from=":r0_5" to="ring_m0" fromLane="0" toLane="1" dir="s" state="M"/>
    <connection from=":r1_0" to="ring_m1" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":r1_0" to="ring_m1" fromLane="1" toLane="1" dir="r" state="M"/>
    <connection from=":r1_2" to="out1" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":r1_3" to="ring_m1" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":r1_4" to="out1" fromLane="0" toLane="1" via=":r1_6_0" dir="r" state="m"/>
    <connection from=":r1_6" to="out1" fromLane="0" toLane="1" dir="r" state="M"/>
    <connection from=":r1_5" to="ring_m1" fromLane="0" toLane="1" dir="s" state="M"/>
    <connection from=":r2_0" to="ring_m2" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":r2_0" to="ring_m2" fromLane="1" toLane="1" dir="r" state="M"/>
    <connection from=":r2_2" to="out2" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":r2_3" to="ring_m2" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":r2_4" to="out2" fromLane="0" toLane="1" via=":r2_6_0" dir="r" state="m"/>
    <connection from=":r2_6" to="out2" fromLane="0" toLane="1" dir="r" state="M"/>
    <connection from=":r2_5" to="ring_m2" fromLane="0" toLane="1" dir="s" state="M"/>
    <connection from=":r3_0" to="out3" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":r3_1" to="ring_m3" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":r3_2" to="out3" fromLane="0" toLane="1" via=":r3_6_0" dir="r" state="m"/>
    <connection from=":r3_6" to="out3" fromLane="0" toLane="1" dir="r" state="M"/>
    <connection from=":r3_3" to="ring_m3" fromLane="0" toLane="1" dir="s" state="M"/>
    <connection from=":r3_4" to="ring_m3" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":r3_4" to="ring_m3" fromLane="1" toLane="1" dir="r" state="M"/>

    <roundabout nodes="r0 r1 r2 r3" edges="ring_m0 ring_m1 ring_m2 ring_m3"/>

</net>
