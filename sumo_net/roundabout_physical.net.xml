<?xml version="1.0" encoding="UTF-8"?>

<net version="1.20" junctionLinkDetail="5" limitTurnSpeed="5.500" avoidOverlap="0" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="0.000,0.000" convBoundary="-124.000,-124.000,124.000,124.000" origBoundary="-124.000,-124.000,124.000,124.000" projParameter="!"/>

    <edge id=":d0_0" function="internal">
        <lane id=":d0_0_0" index="0" speed="5.148" length="3.836" width="4.000" shape="-7.842,-24.780 -7.146,-25.168 -6.648,-25.833 -6.350,-26.774 -6.250,-27.991"/>
    </edge>
    <edge id=":d0_1" function="internal">
        <lane id=":d0_1_0" index="0" speed="11.038" length="7.939" width="4.000" shape="-7.842,-24.780 -5.593,-25.468 -4.016,-25.829 -2.404,-25.968 -0.053,-25.991"/>
    </edge>
    <edge id=":d0_2" function="internal">
        <lane id=":d0_2_0" index="0" speed="7.500" length="3.691" width="4.000" shape="-7.027,-20.845 -4.937,-21.854 -3.980,-22.834"/>
    </edge>
    <edge id=":d0_3" function="internal">
        <lane id=":d0_3_0" index="0" speed="12.000" length="7.102" width="4.000" shape="-7.027,-20.845 -5.023,-21.499 -3.620,-21.897 -2.188,-22.065 -0.095,-22.026"/>
    </edge>
    <edge id=":d0_4" function="internal">
        <lane id=":d0_4_0" index="0" speed="7.500" length="5.580" width="4.000" shape="-3.980,-22.834 -3.444,-23.382 -2.549,-25.427 -2.250,-27.991"/>
    </edge>
    <edge id=":d1_0" function="internal">
        <lane id=":d1_0_0" index="0" speed="5.148" length="3.836" width="4.000" shape="24.780,-7.842 25.168,-7.146 25.833,-6.648 26.774,-6.350 27.991,-6.250"/>
    </edge>
    <edge id=":d1_1" function="internal">
        <lane id=":d1_1_0" index="0" speed="11.038" length="7.939" width="4.000" shape="24.780,-7.842 25.468,-5.593 25.829,-4.016 25.968,-2.404 25.991,-0.053"/>
    </edge>
    <edge id=":d1_2" function="internal">
        <lane id=":d1_2_0" index="0" speed="7.500" length="3.691" width="4.000" shape="20.845,-7.027 21.854,-4.937 22.834,-3.980"/>
    </edge>
    <edge id=":d1_3" function="internal">
        <lane id=":d1_3_0" index="0" speed="12.000" length="7.102" width="4.000" shape="20.845,-7.027 21.499,-5.023 21.897,-3.620 22.065,-2.188 22.026,-0.095"/>
    </edge>
    <edge id=":d1_4" function="internal">
        <lane id=":d1_4_0" index="0" speed="7.500" length="5.580" width="4.000" shape="22.834,-3.980 23.382,-3.444 25.427,-2.549 27.991,-2.250"/>
    </edge>
    <edge id=":d2_0" function="internal">
        <lane id=":d2_0_0" index="0" speed="5.148" length="3.836" width="4.000" shape="7.842,24.780 7.146,25.168 6.648,25.833 6.350,26.774 6.250,27.991"/>
    </edge>
    <edge id=":d2_1" function="internal">
        <lane id=":d2_1_0" index="0" speed="11.038" length="7.939" width="4.000" shape="7.842,24.780 5.593,25.468 4.016,25.829 2.404,25.968 0.053,25.991"/>
    </edge>
    <edge id=":d2_2" function="internal">
        <lane id=":d2_2_0" index="0" speed="7.500" length="3.691" width="4.000" shape="7.027,20.845 4.937,21.854 3.980,22.834"/>
    </edge>
    <edge id=":d2_3" function="internal">
        <lane id=":d2_3_0" index="0" speed="12.000" length="7.102" width="4.000" shape="7.027,20.845 5.023,21.499 3.620,21.897 2.188,22.065 0.095,22.026"/>
    </edge>
    <edge id=":d2_4" function="internal">
        <lane id=":d2_4_0" index="0" speed="7.500" length="5.580" width="4.000" shape="3.980,22.834 3.444,23.382 2.549,25.427 2.250,27.991"/>
    </edge>
    <edge id=":d3_0" function="internal">
        <lane id=":d3_0_0" index="0" speed="5.148" length="3.836" width="4.000" shape="-24.780,7.842 -25.168,7.146 -25.833,6.648 -26.774,6.350 -27.991,6.250"/>
    </edge>
    <edge id=":d3_1" function="internal">
        <lane id=":d3_1_0" index="0" speed="11.038" length="7.939" width="4.000" shape="-24.780,7.842 -25.468,5.593 -25.829,4.016 -25.968,2.404 -25.991,0.053"/>
    </edge>
    <edge id=":d3_2" function="internal">
        <lane id=":d3_2_0" index="0" speed="7.500" length="3.691" width="4.000" shape="-20.845,7.027 -21.854,4.937 -22.834,3.980"/>
    </edge>
    <edge id=":d3_3" function="internal">
        <lane id=":d3_3_0" index="0" speed="12.000" length="7.102" width="4.000" shape="-20.845,7.027 -21.499,5.023 -21.897,3.620 -22.065,2.188 -22.026,0.095"/>
    </edge>
    <edge id=":d3_4" function="internal">
        <lane id=":d3_4_0" index="0" speed="7.500" length="5.580" width="4.000" shape="-22.834,3.980 -23.382,3.444 -25.427,2.549 -27.991,2.250"/>
    </edge>
    <edge id=":m0_0" function="internal">
        <lane id=":m0_0_0" index="0" speed="5.148" length="3.836" width="4.000" shape="6.250,-27.991 6.350,-26.774 6.648,-25.833 7.146,-25.168 7.842,-24.780"/>
        <lane id=":m0_0_1" index="1" speed="7.500" length="9.271" width="4.000" shape="2.250,-27.991 2.549,-25.427 3.444,-23.382 4.937,-21.854 7.027,-20.845"/>
    </edge>
    <edge id=":m0_2" function="internal">
        <lane id=":m0_2_0" index="0" speed="11.038" length="7.497" width="4.000" shape="0.053,-25.991 2.404,-25.968 4.016,-25.829 5.593,-25.468 7.842,-24.780"/>
        <lane id=":m0_2_1" index="1" speed="12.000" length="7.497" width="4.000" shape="0.105,-22.016 2.195,-21.905 3.625,-21.758 5.026,-21.447 7.027,-20.845"/>
    </edge>
    <edge id=":m1_0" function="internal">
        <lane id=":m1_0_0" index="0" speed="5.148" length="3.836" width="4.000" shape="27.991,6.250 26.774,6.350 25.833,6.648 25.168,7.146 24.780,7.842"/>
        <lane id=":m1_0_1" index="1" speed="7.500" length="9.271" width="4.000" shape="27.991,2.250 25.427,2.549 23.382,3.444 21.854,4.937 20.845,7.027"/>
    </edge>
    <edge id=":m1_2" function="internal">
        <lane id=":m1_2_0" index="0" speed="11.038" length="7.497" width="4.000" shape="25.991,0.053 25.968,2.404 25.829,4.016 25.468,5.593 24.780,7.842"/>
        <lane id=":m1_2_1" index="1" speed="12.000" length="7.497" width="4.000" shape="22.016,0.105 21.905,2.195 21.758,3.625 21.447,5.026 20.845,7.027"/>
    </edge>
    <edge id=":m2_0" function="internal">
        <lane id=":m2_0_0" index="0" speed="5.148" length="3.836" width="4.000" shape="-6.250,27.991 -6.350,26.774 -6.648,25.833 -7.146,25.168 -7.842,24.780"/>
        <lane id=":m2_0_1" index="1" speed="7.500" length="9.271" width="4.000" shape="-2.250,27.991 -2.549,25.427 -3.444,23.382 -4.937,21.854 -7.027,20.845"/>
    </edge>
    <edge id=":m2_2" function="internal">
        <lane id=":m2_2_0" index="0" speed="11.038" length="7.497" width="4.000" shape="-0.053,25.991 -2.404,25.968 -4.016,25.829 -5.593,25.468 -7.842,24.780"/>
        <lane id=":m2_2_1" index="1" speed="12.000" length="7.497" width="4.000" shape="-0.105,22.016 -2.195,21.905 -3.625,21.758 -5.026,21.447 -7.027,20.845"/>
    </edge>
    <edge id=":m3_0" function="internal">
        <lane id=":m3_0_0" index="0" speed="5.148" length="3.836" width="4.000" shape="-27.991,-6.250 -26.774,-6.350 -25.833,-6.648 -25.168,-7.146 -24.780,-7.842"/>
        <lane id=":m3_0_1" index="1" speed="7.500" length="9.271" width="4.000" shape="-27.991,-2.250 -25.427,-2.549 -23.382,-3.444 -21.854,-4.937 -20.845,-7.027"/>
    </edge>
    <edge id=":m3_2" function="internal">
        <lane id=":m3_2_0" index="0" speed="11.038" length="7.497" width="4.000" shape="-25.991,-0.053 -25.968,-2.404 -25.829,-4.016 -25.468,-5.593 -24.780,-7.842"/>
        <lane id=":m3_2_1" index="1" speed="12.000" length="7.497" width="4.000" shape="-22.016,-0.105 -21.905,-2.195 -21.758,-3.625 -21.447,-5.026 -20.845,-7.027"/>
    </edge>

    <edge id="in0" from="in_end0" to="m0" priority="1" spreadType="center">
        <lane id="in0_0" index="0" speed="25.000" length="96.009" width="4.000" shape="6.250,-124.000 6.250,-27.991"/>
        <lane id="in0_1" index="1" speed="25.000" length="96.009" width="4.000" shape="2.250,-124.000 2.250,-27.991"/>
    </edge>
    <edge id="in1" from="in_end1" to="m1" priority="1" spreadType="center">
        <lane id="in1_0" index="0" speed="25.000" length="96.009" width="4.000" shape="124.000,6.250 27.991,6.250"/>
        <lane id="in1_1" index="1" speed="25.000" length="96.009" width="4.000" shape="124.000,2.250 27.991,2.250"/>
    </edge>
    <edge id="in2" from="in_end2" to="m2" priority="1" spreadType="center">
        <lane id="in2_0" index="0" speed="25.000" length="96.009" width="4.000" shape="-6.250,124.000 -6.250,27.991"/>
        <lane id="in2_1" index="1" speed="25.000" length="96.009" width="4.000" shape="-2.250,124.000 -2.250,27.991"/>
    </edge>
    <edge id="in3" from="in_end3" to="m3" priority="1" spreadType="center">
        <lane id="in3_0" index="0" speed="25.000" length="96.009" width="4.000" shape="-124.000,-6.250 -27.991,-6.250"/>
        <lane id="in3_1" index="1" speed="25.000" length="96.009" width="4.000" shape="-124.000,-2.250 -27.991,-2.250"/>
    </edge>
    <edge id="out0" from="d0" to="out_end0" priority="1" spreadType="center">
        <lane id="out0_0" index="0" speed="25.000" length="96.009" width="4.000" shape="-6.250,-27.991 -6.250,-124.000"/>
        <lane id="out0_1" index="1" speed="25.000" length="96.009" width="4.000" shape="-2.250,-27.991 -2.250,-124.000"/>
    </edge>
    <edge id="out1" from="d1" to="out_end1" priority="1" spreadType="center">
        <lane id="out1_0" index="0" speed="25.000" length="96.009" width="4.000" shape="27.991,-6.250 124.000,-6.250"/>
        <lane id="out1_1" index="1" speed="25.000" length="96.009" width="4.000" shape="27.991,-2.250 124.000,-2.250"/>
    </edge>
    <edge id="out2" from="d2" to="out_end2" priority="1" spreadType="center">
        <lane id="out2_0" index="0" speed="25.000" length="96.009" width="4.000" shape="6.250,27.991 6.250,124.000"/>
        <lane id="out2_1" index="1" speed="25.000" length="96.009" width="4.000" shape="2.250,27.991 2.250,124.000"/>
    </edge>
    <edge id="out3" from="d3" to="out_end3" priority="1" spreadType="center">
        <lane id="out3_0" index="0" speed="25.000" length="96.009" width="4.000" shape="-27.991,6.250 -124.000,6.250"/>
        <lane id="out3_1" index="1" speed="25.000" length="96.009" width="4.000" shape="-27.991,2.250 -124.000,2.250"/>
    </edge>
    <edge id="ring_a0" from="d0" to="m0" priority="2" spreadType="center" shape="-4.250,-23.621 -3.044,-23.806 -1.829,-23.930 -0.610,-23.992 0.610,-23.992 1.829,-23.930 3.044,-23.806 4.250,-23.621">
        <lane id="ring_a0_0" index="0" speed="11.038" length="0.153" width="4.000" shape="-0.053,-25.991 0.053,-25.991"/>
        <lane id="ring_a0_1" index="1" speed="12.000" length="0.153" width="4.000" shape="-0.095,-22.026 0.105,-22.016"/>
    </edge>
    <edge id="ring_a1" from="d1" to="m1" priority="2" spreadType="center" shape="23.621,-4.250 23.806,-3.044 23.930,-1.829 23.992,-0.610 23.992,0.610 23.930,1.829 23.806,3.044 23.621,4.250">
        <lane id="ring_a1_0" index="0" speed="11.038" length="0.153" width="4.000" shape="25.991,-0.053 25.991,0.053"/>
        <lane id="ring_a1_1" index="1" speed="12.000" length="0.153" width="4.000" shape="22.026,-0.095 22.016,0.105"/>
    </edge>
    <edge id="ring_a2" from="d2" to="m2" priority="2" spreadType="center" shape="4.250,23.621 3.044,23.806 1.829,23.930 0.610,23.992 -0.610,23.992 -1.829,23.930 -3.044,23.806 -4.250,23.621">
        <lane id="ring_a2_0" index="0" speed="11.038" length="0.153" width="4.000" shape="0.053,25.991 -0.053,25.991"/>
        <lane id="ring_a2_1" index="1" speed="12.000" length="0.153" width="4.000" shape="0.095,22.026 -0.105,22.016"/>
    </edge>
    <edge id="ring_a3" from="d3" to="m3" priority="2" spreadType="center" shape="-23.621,4.250 -23.806,3.044 -23.930,1.829 -23.992,0.610 -23.992,-0.610 -23.930,-1.829 -23.806,-3.044 -23.621,-4.250">
        <lane id="ring_a3_0" index="0" speed="11.038" length="0.153" width="4.000" shape="-25.991,0.053 -25.991,-0.053"/>
        <lane id="ring_a3_1" index="1" speed="12.000" length="0.153" width="4.000" shape="-22.026,0.095 -22.016,-0.105"/>
    </edge>
    <edge id="ring_m0" from="m0" to="d1" priority="2" spreadType="center" shape="4.250,-23.621 5.440,-23.375 6.615,-23.070 7.774,-22.706 8.913,-22.284 10.029,-21.804 11.119,-21.269 12.181,-20.679 13.212,-20.036 14.208,-19.342 15.169,-18.599 16.090,-17.807 16.971,-16.971 17.807,-16.090 18.599,-15.169 19.342,-14.208 20.036,-13.212 20.679,-12.181 21.269,-11.119 21.804,-10.029 22.284,-8.913 22.706,-7.774 23.070,-6.615 23.375,-5.440 23.621,-4.250">
        <lane id="ring_m0_0" index="0" speed="11.038" length="22.574" width="4.000" shape="7.842,-24.780 8.421,-24.598 9.656,-24.141 10.865,-23.621 12.046,-23.041 13.196,-22.402 14.313,-21.706 15.392,-20.954 16.433,-20.149 17.431,-19.291 18.385,-18.385 19.291,-17.431 20.149,-16.433 20.954,-15.392 21.706,-14.313 22.402,-13.196 23.041,-12.046 23.621,-10.865 24.141,-9.656 24.598,-8.421 24.780,-7.842"/>
        <lane id="ring_m0_1" index="1" speed="12.000" length="22.574" width="4.000" shape="7.027,-20.845 7.127,-20.814 8.170,-20.427 9.193,-19.987 10.192,-19.497 11.166,-18.956 12.111,-18.366 13.024,-17.730 13.905,-17.049 14.749,-16.323 15.557,-15.557 16.323,-14.749 17.049,-13.905 17.730,-13.024 18.366,-12.111 18.956,-11.166 19.497,-10.192 19.987,-9.193 20.427,-8.170 20.814,-7.127 20.845,-7.027"/>
    </edge>
    <edge id="ring_m1" from="m1" to="d2" priority="2" spreadType="center" shape="23.621,4.250 23.375,5.440 23.070,6.615 22.706,7.774 22.284,8.913 21.804,10.029 21.269,11.119 20.679,12.181 20.036,13.212 19.342,14.208 18.599,15.169 17.807,16.090 16.971,16.971 16.090,17.807 15.169,18.599 14.208,19.342 13.212,20.036 12.181,20.679 11.119,21.269 10.029,21.804 8.913,22.284 7.774,22.706 6.615,23.070 5.440,23.375 4.250,23.621">
        <lane id="ring_m1_0" index="0" speed="11.038" length="22.574" width="4.000" shape="24.780,7.842 24.598,8.421 24.141,9.656 23.621,10.865 23.041,12.046 22.402,13.196 21.706,14.313 20.954,15.392 20.149,16.433 19.291,17.431 18.385,18.385 17.431,19.291 16.433,20.149 15.392,20.954 14.313,21.706 13.196,22.402 12.046,23.041 10.865,23.621 9.656,24.141 8.421,24.598 7.842,24.780"/>
        <lane id="ring_m1_1" index="1" speed="12.000" length="22.574" width="4.000" shape="20.845,7.027 20.814,7.127 20.427,8.170 19.987,9.193 19.497,10.192 18.956,11.166 18.366,12.111 17.730,13.024 17.049,13.905 16.323,14.749 15.557,15.557 14.749,16.323 13.905,17.049 13.024,17.730 12.111,18.366 11.166,18.956 10.192,19.497 9.193,19.987 8.170,20.427 7.127,20.814 7.027,20.845"/>
    </edge>
    <edge id="ring_m2" from="m2" to="d3" priority="2" spreadType="center" shape="-4.250,23.621 -5.440,23.375 -6.615,23.070 -7.774,22.706 -8.913,22.284 -10.029,21.804 -11.119,21.269 -12.181,20.679 -13.212,20.036 -14.208,19.342 -15.169,18.599 -16.090,17.807 -16.971,16.971 -17.807,16.090 -18.599,15.169 -19.342,14.208 -20.036,13.212 -20.679,12.181 -21.269,11.119 -21.804,10.029 -22.284,8.913 -22.706,7.774 -23.070,6.615 -23.375,5.440 -23.621,4.250">
        <lane id="ring_m2_0" index="0" speed="11.038" length="22.574" width="4.000" shape="-7.842,24.780 -8.421,24.598 -9.656,24.141 -10.865,23.621 -12.046,23.041 -13.196,22.402 -14.313,21.706 -15.392,20.954 -16.433,20.149 -17.431,19.291 -18.385,18.385 -19.291,17.431 -20.149,16.433 -20.954,15.392 -21.706,14.313 -22.402,13.196 -23.041,12.046 -23.621,10.865 -24.141,9.656 -24.598,8.421 -24.780,7.842"/>
        <lane id="ring_m2_1" index="1" speed="12.000" length="22.574" width="4.000" shape="-7.027,20.845 -7.127,20.814 -8.170,20.427 -9.193,19.987 -10.192,19.497 -11.166,18.956 -12.111,18.366 -13.024,17.730 -13.905,17.049 -14.749,16.323 -15.557,15.557 -16.323,14.749 -17.049,13.905 -17.730,13.024 -18.366,12.111 -18.956,11.166 -19.497,10.192 -19.987,9.193 -20.427,8.170 -20.814,7.127 -20.845,7.027"/>
    </edge>
    <edge id="ring_m3" from="m3" to="d0" priority="2" spreadType="center" shape="-23.621,-4.250 -23.375,-5.440 -23.070,-6.615 -22.706,-7.774 -22.284,-8.913 -21.804,-10.029 -21.269,-11.119 -20.679,-12.181 -20.036,-13.212 -19.342,-14.208 -18.599,-15.169 -17.807,-16.090 -16.971,-16.971 -16.090,-17.807 -15.169,-18.599 -14.208,-19.342 -13.212,-20.036 -12.181,-20.679 -11.119,-21.269 -10.029,-21.804 -8.913,-22.284 -7.774,-22.706 -6.615,-23.070 -5.440,-23.375 -4.250,-23.621">
        <lane id="ring_m3_0" index="0" speed="11.038" length="22.574" width="4.000" shape="-24.780,-7.842 -24.598,-8.421 -24.141,-9.656 -23.621,-10.865 -23.041,-12.046 -22.402,-13.196 -21.706,-14.313 -20.954,-15.392 -20.149,-16.433 -19.291,-17.431 -18.385,-18.385 -17.431,-19.291 -16.433,-20.149 -15.392,-20.954 -14.313,-21.706 -13.196,-22.402 -12.046,-23.041 -10.865,-23.621 -9.656,-24.141 -8.421,-24.598 -7.842,-24.780"/>
        <lane id="ring_m3_1" index="1" speed="12.000" length="22.574" width="4.000" shape="-20.845,-7.027 -20.814,-7.127 -20.427,-8.170 -19.987,-9.193 -19.497,-10.192 -18.956,-11.166 -18.366,-12.111 -17.730,-13.024 -17.049,-13.905 -16.323,-14.749 -15.557,-15.557 -14.749,-16.323 -13.905,-17.049 -13.024,-17.730 -12.111,-18.366 -11.166,-18.956 -10.192,-19.497 -9.193,-19.987 -8.170,-20.427 -7.127,-20.814 -7.027,-20.845"/>
    </edge>

    <junction id="d0" type="priority" x="-4.250" y="-23.621" incLanes="ring_m3_0 ring_m3_1" intLanes=":d0_0_0 :d0_1_0 :d0_4_0 :d0_3_0" shape="0.967,-19.970 -0.250,-27.991 -8.250,-27.991 -8.250,-26.748 -6.618,-18.870" radius="0.000">
        <request index="0" response="0000" foes="0000" cont="0"/>
        <request index="1" response="0000" foes="0100" cont="0"/>
        <request index="2" response="0010" foes="0010" cont="1"/>
        <request index="3" response="0000" foes="0000" cont="0"/>
    </junction>
    <junction id="d1" type="priority" x="23.621" y="-4.250" incLanes="ring_m0_0 ring_m0_1" intLanes=":d1_0_0 :d1_1_0 :d1_4_0 :d1_3_0" shape="19.970,0.967 27.991,-0.250 27.991,-8.250 26.748,-8.250 18.870,-6.618" radius="0.000">
        <request index="0" response="0000" foes="0000" cont="0"/>
        <request index="1" response="0000" foes="0100" cont="0"/>
        <request index="2" response="0010" foes="0010" cont="1"/>
        <request index="3" response="0000" foes="0000" cont="0"/>
    </junction>
    <junction id="d2" type="priority" x="4.250" y="23.621" incLanes="ring_m1_0 ring_m1_1" intLanes=":d2_0_0 :d2_1_0 :d2_4_0 :d2_3_0" shape="0.250,27.991 8.250,27.991 8.250,26.748 6.618,18.870 -0.967,19.970" radius="0.000">
        <request index="0" response="0000" foes="0000" cont="0"/>
        <request index="1" response="0000" foes="0100" cont="0"/>
        <request index="2" response="0010" foes="0010" cont="1"/>
        <request index="3" response="0000" foes="0000" cont="0"/>
    </junction>
    <junction id="d3" type="priority" x="-23.621" y="4.250" incLanes="ring_m2_0 ring_m2_1" intLanes=":d3_0_0 :d3_1_0 :d3_4_0 :d3_3_0" shape="-26.748,8.250 -18.870,6.618 -19.970,-0.967 -27.991,0.250 -27.991,8.250" radius="0.000">
        <request index="0" response="0000" foes="0000" cont="0"/>
        <request index="1" response="0000" foes="0100" cont="0"/>
        <request index="2" response="0010" foes="0010" cont="1"/>
        <request index="3" response="0000" foes="0000" cont="0"/>
    </junction>
    <junction id="in_end0" type="dead_end" x="4.250" y="-124.000" incLanes="" intLanes="" shape="0.250,-124.000 8.250,-124.000"/>
    <junction id="in_end1" type="dead_end" x="124.000" y="4.250" incLanes="" intLanes="" shape="124.000,0.250 124.000,8.250"/>
    <junction id="in_end2" type="dead_end" x="-4.250" y="124.000" incLanes="" intLanes="" shape="-0.250,124.000 -8.250,124.000"/>
    <junction id="in_end3" type="dead_end" x="-124.000" y="-4.250" incLanes="" intLanes="" shape="-124.000,-0.250 -124.000,-8.250"/>
    <junction id="m0" type="priority" x="4.250" y="-23.621" incLanes="in0_0 in0_1 ring_a0_0 ring_a0_1" intLanes=":m0_0_0 :m0_0_1 :m0_2_0 :m0_2_1" shape="6.618,-18.870 8.250,-26.748 8.250,-27.991 0.250,-27.991 -0.967,-19.970" radius="0.000">
        <request index="0" response="0100" foes="0100" cont="0"/>
        <request index="1" response="1100" foes="1100" cont="0"/>
        <request index="2" response="0000" foes="0011" cont="0"/>
        <request index="3" response="0000" foes="0010" cont="0"/>
    </junction>
    <junction id="m1" type="priority" x="23.621" y="4.250" incLanes="in1_0 in1_1 ring_a1_0 ring_a1_1" intLanes=":m1_0_0 :m1_0_1 :m1_2_0 :m1_2_1" shape="27.991,8.250 27.991,0.250 19.970,-0.967 18.870,6.618 26.748,8.250" radius="0.000">
        <request index="0" response="0100" foes="0100" cont="0"/>
        <request index="1" response="1100" foes="1100" cont="0"/>
        <request index="2" response="0000" foes="0011" cont="0"/>
        <request index="3" response="0000" foes="0010" cont="0"/>
    </junction>
    <junction id="m2" type="priority" x="-4.250" y="23.621" incLanes="in2_0 in2_1 ring_a2_0 ring_a2_1" intLanes=":m2_0_0 :m2_0_1 :m2_2_0 :m2_2_1" shape="-8.250,27.991 -0.250,27.991 0.967,19.970 -6.618,18.870 -8.250,26.748" radius="0.000">
        <request index="0" response="0100" foes="0100" cont="0"/>
        <request index="1" response="1100" foes="1100" cont="0"/>
        <request index="2" response="0000" foes="0011" cont="0"/>
        <request index="3" response="0000" foes="0010" cont="0"/>
    </junction>
    <junction id="m3" type="priority" x="-23.621" y="-4.250" incLanes="in3_0 in3_1 ring_a3_0 ring_a3_1" intLanes=":m3_0_0 :m3_0_1 :m3_2_0 :m3_2_1" shape="-18.870,-6.618 -26.748,-8.250 -27.991,-8.250 -27.991,-0.250 -19.970,0.967" radius="0.000">
        <request index="0" response="0100" foes="0100" cont="0"/>
        <request index="1" response="1100" foes="1100" cont="0"/>
        <request index="2" response="0000" foes="0011" cont="0"/>
        <request index="3" response="0000" foes="0010" cont="0"/>
    </junction>
    <junction id="out_end0" type="dead_end" x="-4.250" y="-124.000" incLanes="out0_0 out0_1" intLanes="" shape="-8.250,-124.000 -0.250,-124.000"/>
    <junction id="out_end1" type="dead_end" x="124.000" y="-4.250" incLanes="out1_0 out1_1" intLanes="" shape="124.000,-8.250 124.000,-0.250"/>
    <junction id="out_end2" type="dead_end" x="4.250" y="124.000" incLanes="out2_0 out2_1" intLanes="" shape="8.250,124.000 0.250,124.000"/>
    <junction id="out_end3" type="dead_end" x="-124.000" y="4.250" incLanes="out3_0 out3_1" intLanes="" shape="-124.000,8.250 -124.000,0.250"/>

    <junction id=":d0_4_0" type="internal" x="-3.980" y="-22.834" incLanes=":d0_2_0 ring_m3_0" intLanes=":d0_1_0"/>
    <junction id=":d1_4_0" type="internal" x="22.834" y="-3.980" incLanes=":d1_2_0 ring_m0_0" intLanes=":d1_1_0"/>
    <junction id=":d2_4_0" type="internal" x="3.980" y="22.834" incLanes=":d2_2_0 ring_m1_0" intLanes=":d2_1_0"/>
    <junction id=":d3_4_0" type="internal" x="-22.834" y="3.980" incLanes=":d3_2_0 ring_m2_0" intLanes=":d3_1_0"/>

    <connection from="in0" to="ring_m0" fromLane="0" toLane="0" via=":m0_0_0" dir="r" state="m" visibility="9.000"/>
    <connection from="in0" to="ring_m0" fromLane="1" toLane="1" via=":m0_0_1" dir="r" state="m" visibility="9.000"/>
    <connection from="in1" to="ring_m1" fromLane="0" toLane="0" via=":m1_0_0" dir="r" state="m" visibility="9.000"/>
    <connection from="in1" to="ring_m1" fromLane="1" toLane="1" via=":m1_0_1" dir="r" state="m" visibility="9.000"/>
    <connection from="in2" to="ring_m2" fromLane="0" toLane="0" via=":m2_0_0" dir="r" state="m" visibility="9.000"/>
    <connection from="in2" to="ring_m2" fromLane="1" toLane="1" via=":m2_0_1" dir="r" state="m" visibility="9.000"/>
    <connection from="in3" to="ring_m3" fromLane="0" toLane="0" via=":m3_0_0" dir="r" state="m" visibility="9.000"/>
    <connection from="in3" to="ring_m3" fromLane="1" toLane="1" via=":m3_0_1" dir="r" state="m" visibility="9.000"/>
    <connection from="ring_a0" to="ring_m0" fromLane="0" toLane="0" via=":m0_2_0" dir="s" state="M"/>
    <connection from="ring_a0" to="ring_m0" fromLane="1" toLane="1" via=":m0_2_1" dir="s" state="M"/>
    <connection from="ring_a1" to="ring_m1" fromLane="0" toLane="0" via=":m1_2_0" dir="s" state="M"/>
    <connection from="ring_a1" to="ring_m1" fromLane="1" toLane="1" via=":m1_2_1" dir="s" state="M"/>
    <connection from="ring_a2" to="ring_m2" fromLane="0" toLane="0" via=":m2_2_0" dir="s" state="M"/>
    <connection from="ring_a2" to="ring_m2" fromLane="1" toLane="1" via=":m2_2_1" dir="s" state="M"/>
    <connection from="ring_a3" to="ring_m3" fromLane="0" toLane="0" via=":m3_2_0" dir="s" state="M"/>
    <connection from="ring_a3" to="ring_m3" fromLane="1" toLane="1" via=":m3_2_1" dir="s" state="M"/>
    <connection from="ring_m0" to="out1" fromLane="0" toLane="0" via=":d1_0_0" dir="r" state="M"/>
    <connection from="ring_m0" to="ring_a1" fromLane="0" toLane="0" via=":d1_1_0" dir="s" state="M"/>
    <connection from="ring_m0" to="out1" fromLane="1" toLane="1" via=":d1_2_0" dir="r" state="m"/>
    <connection from="ring_m0" to="ring_a1" fromLane="1" toLane="1" via=":d1_3_0" dir="s" state="M"/>
    <connection from="ring_m1" to="out2" fromLane="0" toLane="0" via=":d2_0_0" dir="r" state="M"/>
    <connection from="ring_m1" to="ring_a2" fromLane="0" toLane="0" via=":d2_1_0" dir="s" state="M"/>
    <connection from="ring_m1" to="out2" fromLane="1" toLane="1" via=":d2_2_0" dir="r" state="m"/>
    <connection from="ring_m1" to="ring_a2" fromLane="1" toLane="1" via=":d2_3_0" dir="s" state="M"/>
    <connection from="ring_m2" to="out3" fromLane="0" toLane="0" via=":d3_0_0" dir="r" state="M"/>
    <connection from="ring_m2" to="ring_a3" fromLane="0" toLane="0" via=":d3_1_0" dir="s" state="M"/>
    <connection from="ring_m2" to="out3" fromLane="1" toLane="1" via=":d3_2_0" dir="r" state="m"/>
    <connection from="ring_m2" to="ring_a3" fromLane="1" toLane="1" via=":d3_3_0" dir="s" state="M"/>
    <connection from="ring_m3" to="out0" fromLane="0" toLane="0" via=":d0_0_0" dir="r" state="M"/>
    <connection from="ring_m3" to="ring_a0" fromLane="0" toLane="0" via=":d0_1_0" dir="s" state="M"/>
    <connection from="ring_m3" to="out0" fromLane="1" toLane="1" via=":d0_2_0" dir="r" state="m"/>
    <connection from="ring_m3" to="ring_a0" fromLane="1" toLane="1" via=":d0_3_0" dir="s" state="M"/>

    <connection from=":d0_0" to="out0" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":d0_1" to="ring_a0" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":d0_2" to="out0" fromLane="0" toLane="1" via=":d0_4_0" dir="r" state="m"/>
    <connection from=":d0_4" to="out0" fromLane="0" toLane="1" dir="r" state="M"/>
    <connection from=":d0_3" to="ring_a0" fromLane="0" toLane="1" dir="s" state="M"/>
    <connection from=":d1_0" to="out1" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":d1_1" to="ring_a1" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":d1_2" to="out1" fromLane="0" toLane="1" via=":d1_4_0" dir="r" state="m"/>
    <connection from=":d1_4" to="out1" fromLane="0" toLane="1" dir="r" state="M"/>
    <connection from=":d1_3" to="ring_a1" fromLane="0" toLane="1" dir="s" state="M"/>
    <connection from=":d2_0" to="out2" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":d2_1" to="ring_a2" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":d2_2" to="out2" fromLane="0" toLane="1" via=":d2_4_0" dir="r" state="m"/>
    <connection from=":d2_4" to="out2" fromLane="0" toLane="1" dir="r" state="M"/>
    <connection from=":d2_3" to="ring_a2" fromLane="0" toLane="1" dir="s" state="M"/>
    <connection from=":d3_0" to="out3" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":d3_1" to="ring_a3" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":d3_2" to="out3" fromLane="0" toLane="1" via=":d3_4_0" dir="r" state="m"/>
    <connection from=":d3_4" to="out3" fromLane="0" toLane="1" dir="r" state="M"/>
    <connection from=":d3_3" to="ring_a3" fromLane="0" toLane="1" dir="s" state="M"/>
    <connection from=":m0_0" to="ring_m0" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":m0_0" to="ring_m0" fromLane="1" toLane="1" dir="r" state="M"/>
    <connection from=":m0_2" to="ring_m0" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":m0_2" to="ring_m0" fromLane="1" toLane="1" dir="s" state="M"/>
    <connection from=":m1_0" to="ring_m1" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":m1_0" to="ring_m1" fromLane="1" toLane="1" dir="r" state="M"/>
    <connection from=":m1_2" to="ring_m1" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":m1_2" to="ring_m1" fromLane="1" toLane="1" dir="s" state="M"/>
    <connection from=":m2_0" to="ring_m2" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":m2_0" to="ring_m2" fromLane="1" toLane="1" dir="r" state="M"/>
    <connection from=":m2_2" to="ring_m2" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":m2_2" to="ring_m2" fromLane="1" toLane="1" dir="s" state="M"/>
    <connection from=":m3_0" to="ring_m3" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":m3_0" to="ring_m3" fromLane="1" toLane="1" dir="r" state="M"/>
    <connection from=":m3_2" to="ring_m3" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":m3_2" to="ring_m3" fromLane="1" toLane="1" dir="s" state="M"/>

    <roundabout nodes="d0 d1 d2 d3 m0 m1 m2 m3" edges="ring_a0 ring_a1 ring_a2 ring_a3 ring_m0 ring_m1 ring_m2 ring_m3"/>

</net>
