<?xml version="1.0" encoding="UTF-8"?>

<net version="1.20" junctionLinkDetail="5" avoidOverlap="0" xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance" xsi:noNamespaceSchemaLocation="http://sumo.dlr.de/xsd/net_file.xsd">

    <location netOffset="0.000,0.000" convBoundary="-123.476,-123.476,123.476,123.476" origBoundary="-123.476,-123.476,123.476,123.476" projParameter="!"/>

    <edge id=":d0_0" function="internal">
        <lane id=":d0_0_0" index="0" speed="25.000" length="9.497" width="4.000" shape="-11.430,-23.350 -9.488,-24.609 -8.100,-26.326 -7.268,-28.500 -6.990,-31.132"/>
    </edge>
    <edge id=":d0_1" function="internal">
        <lane id=":d0_1_0" index="0" speed="25.000" length="11.958" width="4.000" shape="-11.430,-23.350 -8.233,-24.898 -5.938,-25.859 -3.546,-26.257 -0.057,-26.112"/>
    </edge>
    <edge id=":d0_2" function="internal">
        <lane id=":d0_2_0" index="0" speed="25.000" length="5.219" width="4.000" shape="-10.453,-19.352 -7.188,-21.563 -6.354,-22.528"/>
    </edge>
    <edge id=":d0_3" function="internal">
        <lane id=":d0_3_0" index="0" speed="25.000" length="11.149" width="4.000" shape="-10.453,-19.352 -7.557,-20.969 -5.450,-22.012 -3.235,-22.441 -0.018,-22.214"/>
    </edge>
    <edge id=":d0_4" function="internal">
        <lane id=":d0_4_0" index="0" speed="25.000" length="9.485" width="4.000" shape="-6.354,-22.528 -4.856,-24.263 -3.456,-27.453 -2.990,-31.132"/>
    </edge>
    <edge id=":d1_0" function="internal">
        <lane id=":d1_0_0" index="0" speed="25.000" length="9.480" width="4.000" shape="23.347,-11.424 24.627,-9.484 26.350,-8.099 28.516,-7.267 31.126,-6.990"/>
    </edge>
    <edge id=":d1_1" function="internal">
        <lane id=":d1_1_0" index="0" speed="25.000" length="11.928" width="4.000" shape="23.347,-11.424 24.899,-8.244 25.825,-5.952 26.195,-3.556 26.076,-0.066"/>
    </edge>
    <edge id=":d1_2" function="internal">
        <lane id=":d1_2_0" index="0" speed="25.000" length="5.147" width="4.000" shape="19.354,-10.445 21.607,-7.183 22.504,-6.412"/>
    </edge>
    <edge id=":d1_3" function="internal">
        <lane id=":d1_3_0" index="0" speed="25.000" length="11.125" width="4.000" shape="19.354,-10.445 20.982,-7.568 22.000,-5.463 22.403,-3.245 22.186,-0.026"/>
    </edge>
    <edge id=":d1_4" function="internal">
        <lane id=":d1_4_0" index="0" speed="25.000" length="9.523" width="4.000" shape="22.504,-6.412 24.319,-4.854 27.492,-3.456 31.126,-2.990"/>
    </edge>
    <edge id=":d2_0" function="internal">
        <lane id=":d2_0_0" index="0" speed="25.000" length="9.483" width="4.000" shape="11.424,23.347 9.484,24.627 8.099,26.350 7.267,28.518 6.990,31.129"/>
    </edge>
    <edge id=":d2_1" function="internal">
        <lane id=":d2_1_0" index="0" speed="25.000" length="11.958" width="4.000" shape="11.424,23.347 8.241,24.918 5.946,25.878 3.550,26.264 0.060,26.112"/>
    </edge>
    <edge id=":d2_2" function="internal">
        <lane id=":d2_2_0" index="0" speed="25.000" length="5.200" width="4.000" shape="10.445,19.354 7.183,21.607 6.378,22.544"/>
    </edge>
    <edge id=":d2_3" function="internal">
        <lane id=":d2_3_0" index="0" speed="25.000" length="11.148" width="4.000" shape="10.445,19.354 7.565,20.995 5.458,22.034 3.240,22.449 0.021,22.215"/>
    </edge>
    <edge id=":d2_4" function="internal">
        <lane id=":d2_4_0" index="0" speed="25.000" length="9.473" width="4.000" shape="6.378,22.544 4.854,24.320 3.456,27.494 2.990,31.129"/>
    </edge>
    <edge id=":d3_0" function="internal">
        <lane id=":d3_0_0" index="0" speed="25.000" length="9.494" width="4.000" shape="-23.350,11.430 -24.609,9.488 -26.325,8.100 -28.499,7.268 -31.129,6.990"/>
    </edge>
    <edge id=":d3_1" function="internal">
        <lane id=":d3_1_0" index="0" speed="25.000" length="11.924" width="4.000" shape="-23.350,11.430 -24.878,8.238 -25.807,5.945 -26.188,3.554 -26.076,0.066"/>
    </edge>
    <edge id=":d3_2" function="internal">
        <lane id=":d3_2_0" index="0" speed="25.000" length="5.166" width="4.000" shape="-19.352,10.453 -21.562,7.188 -22.488,6.389"/>
    </edge>
    <edge id=":d3_3" function="internal">
        <lane id=":d3_3_0" index="0" speed="25.000" length="11.123" width="4.000" shape="-19.352,10.453 -20.956,7.561 -21.978,5.456 -22.395,3.243 -22.186,0.026"/>
    </edge>
    <edge id=":d3_4" function="internal">
        <lane id=":d3_4_0" index="0" speed="25.000" length="9.535" width="4.000" shape="-22.488,6.389 -24.262,4.856 -27.451,3.456 -31.129,2.990"/>
    </edge>
    <edge id=":m0_0" function="internal">
        <lane id=":m0_0_0" index="0" speed="25.000" length="9.483" width="4.000" shape="6.990,-31.129 7.267,-28.518 8.099,-26.350 9.484,-24.627 11.424,-23.347"/>
        <lane id=":m0_0_1" index="1" speed="25.000" length="14.673" width="4.000" shape="2.990,-31.129 3.456,-27.494 4.854,-24.320 7.183,-21.607 10.445,-19.354"/>
    </edge>
    <edge id=":m0_2" function="internal">
        <lane id=":m0_2_0" index="0" speed="25.000" length="11.240" width="4.000" shape="0.142,-26.093 3.607,-25.788 5.986,-25.455 8.264,-24.755 11.424,-23.347"/>
        <lane id=":m0_2_1" index="1" speed="25.000" length="11.240" width="4.000" shape="0.180,-22.186 3.350,-21.787 5.535,-21.443 7.608,-20.763 10.445,-19.354"/>
    </edge>
    <edge id=":m1_0" function="internal">
        <lane id=":m1_0_0" index="0" speed="25.000" length="9.480" width="4.000" shape="31.126,6.990 28.516,7.267 26.350,8.099 24.627,9.484 23.347,11.424"/>
        <lane id=":m1_0_1" index="1" speed="25.000" length="14.670" width="4.000" shape="31.126,2.990 27.492,3.456 24.319,4.854 21.607,7.183 19.354,10.445"/>
    </edge>
    <edge id=":m1_2" function="internal">
        <lane id=":m1_2_0" index="0" speed="25.000" length="11.247" width="4.000" shape="26.060,0.134 25.797,3.603 25.471,5.985 24.762,8.263 23.347,11.424"/>
        <lane id=":m1_2_1" index="1" speed="25.000" length="11.247" width="4.000" shape="22.160,0.172 21.785,3.346 21.449,5.533 20.766,7.608 19.354,10.445"/>
    </edge>
    <edge id=":m2_0" function="internal">
        <lane id=":m2_0_0" index="0" speed="25.000" length="9.497" width="4.000" shape="-6.990,31.132 -7.268,28.500 -8.100,26.326 -9.488,24.609 -11.430,23.350"/>
        <lane id=":m2_0_1" index="1" speed="25.000" length="14.703" width="4.000" shape="-2.990,31.132 -3.456,27.453 -4.856,24.263 -7.188,21.563 -10.453,19.352"/>
    </edge>
    <edge id=":m2_2" function="internal">
        <lane id=":m2_2_0" index="0" speed="25.000" length="11.242" width="4.000" shape="-0.139,26.094 -3.603,25.781 -5.978,25.436 -8.256,24.735 -11.430,23.350"/>
        <lane id=":m2_2_1" index="1" speed="25.000" length="11.242" width="4.000" shape="-0.177,22.187 -3.346,21.779 -5.526,21.422 -7.600,20.738 -10.453,19.352"/>
    </edge>
    <edge id=":m3_0" function="internal">
        <lane id=":m3_0_0" index="0" speed="25.000" length="9.494" width="4.000" shape="-31.129,-6.990 -28.499,-7.268 -26.325,-8.100 -24.609,-9.488 -23.350,-11.430"/>
        <lane id=":m3_0_1" index="1" speed="25.000" length="14.701" width="4.000" shape="-31.129,-2.990 -27.451,-3.456 -24.262,-4.856 -21.562,-7.188 -19.352,-10.453"/>
    </edge>
    <edge id=":m3_2" function="internal">
        <lane id=":m3_2_0" index="0" speed="25.000" length="11.247" width="4.000" shape="-26.060,-0.134 -25.790,-3.601 -25.452,-5.978 -24.742,-8.257 -23.350,-11.430"/>
        <lane id=":m3_2_1" index="1" speed="25.000" length="11.247" width="4.000" shape="-22.160,-0.172 -21.777,-3.345 -21.426,-5.526 -20.741,-7.601 -19.352,-10.453"/>
    </edge>

    <edge id="in0" from="in_end0" to="m0" priority="1" spreadType="center">
        <lane id="in0_0" index="0" speed="25.000" length="92.347" width="4.000" shape="6.990,-123.476 6.990,-31.129"/>
        <lane id="in0_1" index="1" speed="25.000" length="92.347" width="4.000" shape="2.990,-123.476 2.990,-31.129"/>
    </edge>
    <edge id="in1" from="in_end1" to="m1" priority="1" spreadType="center">
        <lane id="in1_0" index="0" speed="25.000" length="92.350" width="4.000" shape="123.476,6.990 31.126,6.990"/>
        <lane id="in1_1" index="1" speed="25.000" length="92.350" width="4.000" shape="123.476,2.990 31.126,2.990"/>
    </edge>
    <edge id="in2" from="in_end2" to="m2" priority="1" spreadType="center">
        <lane id="in2_0" index="0" speed="25.000" length="92.344" width="4.000" shape="-6.990,123.476 -6.990,31.132"/>
        <lane id="in2_1" index="1" speed="25.000" length="92.344" width="4.000" shape="-2.990,123.476 -2.990,31.132"/>
    </edge>
    <edge id="in3" from="in_end3" to="m3" priority="1" spreadType="center">
        <lane id="in3_0" index="0" speed="25.000" length="92.347" width="4.000" shape="-123.476,-6.990 -31.129,-6.990"/>
        <lane id="in3_1" index="1" speed="25.000" length="92.347" width="4.000" shape="-123.476,-2.990 -31.129,-2.990"/>
    </edge>
    <edge id="out0" from="d0" to="out_end0" priority="1" spreadType="center">
        <lane id="out0_0" index="0" speed="25.000" length="92.344" width="4.000" shape="-6.990,-31.132 -6.990,-123.476"/>
        <lane id="out0_1" index="1" speed="25.000" length="92.344" width="4.000" shape="-2.990,-31.132 -2.990,-123.476"/>
    </edge>
    <edge id="out1" from="d1" to="out_end1" priority="1" spreadType="center">
        <lane id="out1_0" index="0" speed="25.000" length="92.350" width="4.000" shape="31.126,-6.990 123.476,-6.990"/>
        <lane id="out1_1" index="1" speed="25.000" length="92.350" width="4.000" shape="31.126,-2.990 123.476,-2.990"/>
    </edge>
    <edge id="out2" from="d2" to="out_end2" priority="1" spreadType="center">
        <lane id="out2_0" index="0" speed="25.000" length="92.347" width="4.000" shape="6.990,31.129 6.990,123.476"/>
        <lane id="out2_1" index="1" speed="25.000" length="92.347" width="4.000" shape="2.990,31.129 2.990,123.476"/>
    </edge>
    <edge id="out3" from="d3" to="out_end3" priority="1" spreadType="center">
        <lane id="out3_0" index="0" speed="25.000" length="92.347" width="4.000" shape="-31.129,6.990 -123.476,6.990"/>
        <lane id="out3_1" index="1" speed="25.000" length="92.347" width="4.000" shape="-31.129,2.990 -123.476,2.990"/>
    </edge>
    <edge id="ring_d0" from="d0" to="m0" priority="2" spreadType="center" shape="-4.990,-23.476 -3.892,-23.682 -2.786,-23.838 -1.674,-23.942 -0.558,-23.994 0.558,-23.994 1.674,-23.942 2.786,-23.838 3.892,-23.682 4.990,-23.476">
        <lane id="ring_d0_0" index="0" speed="25.000" length="0.200" width="4.000" shape="-0.057,-26.112 0.142,-26.093"/>
        <lane id="ring_d0_1" index="1" speed="25.000" length="0.200" width="4.000" shape="-0.018,-22.214 0.180,-22.186"/>
    </edge>
    <edge id="ring_d1" from="d1" to="m1" priority="2" spreadType="center" shape="23.476,-4.990 23.705,-3.754 23.869,-2.509 23.967,-1.256 24.000,0.000 23.967,1.256 23.869,2.509 23.705,3.754 23.476,4.990">
        <lane id="ring_d1_0" index="0" speed="25.000" length="0.200" width="4.000" shape="26.076,-0.066 26.060,0.134"/>
        <lane id="ring_d1_1" index="1" speed="25.000" length="0.200" width="4.000" shape="22.186,-0.026 22.160,0.172"/>
    </edge>
    <edge id="ring_d2" from="d2" to="m2" priority="2" spreadType="center" shape="4.990,23.476 3.892,23.682 2.786,23.838 1.674,23.942 0.558,23.994 -0.558,23.994 -1.674,23.942 -2.786,23.838 -3.892,23.682 -4.990,23.476">
        <lane id="ring_d2_0" index="0" speed="25.000" length="0.200" width="4.000" shape="0.060,26.112 -0.139,26.094"/>
        <lane id="ring_d2_1" index="1" speed="25.000" length="0.200" width="4.000" shape="0.021,22.215 -0.177,22.187"/>
    </edge>
    <edge id="ring_d3" from="d3" to="m3" priority="2" spreadType="center" shape="-23.476,4.990 -23.705,3.754 -23.869,2.509 -23.967,1.256 -24.000,0.000 -23.967,-1.256 -23.869,-2.509 -23.705,-3.754 -23.476,-4.990">
        <lane id="ring_d3_0" index="0" speed="25.000" length="0.200" width="4.000" shape="-26.076,0.066 -26.060,-0.134"/>
        <lane id="ring_d3_1" index="1" speed="25.000" length="0.200" width="4.000" shape="-22.186,0.026 -22.160,-0.172"/>
    </edge>
    <edge id="ring_m0" from="m0" to="d1" priority="2" spreadType="center" shape="4.990,-23.476 6.212,-23.182 7.416,-22.825 8.601,-22.406 9.762,-21.925 10.896,-21.384 12.000,-20.785 13.071,-20.128 14.107,-19.416 15.104,-18.652 16.059,-17.835 16.971,-16.971 17.835,-16.059 18.652,-15.104 19.416,-14.107 20.128,-13.071 20.785,-12.000 21.384,-10.896 21.925,-9.762 22.406,-8.601 22.825,-7.416 23.182,-6.212 23.476,-4.990">
        <lane id="ring_m0_0" index="0" speed="25.000" length="14.978" width="4.000" shape="11.424,-23.347 11.804,-23.166 13.000,-22.517 14.161,-21.805 15.282,-21.034 16.363,-20.206 17.397,-19.321 18.385,-18.385 19.321,-17.397 20.206,-16.363 21.034,-15.282 21.805,-14.161 22.517,-13.000 23.166,-11.804 23.347,-11.424"/>
        <lane id="ring_m0_1" index="1" speed="25.000" length="14.978" width="4.000" shape="10.445,-19.354 11.000,-19.053 11.981,-18.451 12.932,-17.798 13.845,-17.098 14.721,-16.349 15.557,-15.557 16.349,-14.721 17.098,-13.845 17.798,-12.932 18.451,-11.981 19.053,-11.000 19.354,-10.445"/>
    </edge>
    <edge id="ring_m1" from="m1" to="d2" priority="2" spreadType="center" shape="23.476,4.990 23.182,6.212 22.825,7.416 22.406,8.601 21.925,9.762 21.384,10.896 20.785,12.000 20.128,13.071 19.416,14.107 18.652,15.104 17.835,16.059 16.971,16.971 16.059,17.835 15.104,18.652 14.107,19.416 13.071,20.128 12.000,20.785 10.896,21.384 9.762,21.925 8.601,22.406 7.416,22.825 6.212,23.182 4.990,23.476">
        <lane id="ring_m1_0" index="0" speed="25.000" length="14.978" width="4.000" shape="23.347,11.424 23.166,11.804 22.517,13.000 21.805,14.161 21.034,15.282 20.206,16.363 19.321,17.397 18.385,18.385 17.397,19.321 16.363,20.206 15.282,21.034 14.161,21.805 13.000,22.517 11.804,23.166 11.424,23.347"/>
        <lane id="ring_m1_1" index="1" speed="25.000" length="14.978" width="4.000" shape="19.354,10.445 19.053,11.000 18.451,11.981 17.798,12.932 17.098,13.845 16.349,14.721 15.557,15.557 14.721,16.349 13.845,17.098 12.932,17.798 11.981,18.451 11.000,19.053 10.445,19.354"/>
    </edge>
    <edge id="ring_m2" from="m2" to="d3" priority="2" spreadType="center" shape="-4.990,23.476 -6.159,23.196 -7.312,22.859 -8.448,22.464 -9.562,22.013 -10.652,21.507 -11.715,20.947 -12.749,20.334 -13.751,19.670 -14.718,18.957 -15.649,18.196 -16.540,17.390 -17.390,16.540 -18.196,15.649 -18.957,14.718 -19.670,13.751 -20.334,12.749 -20.947,11.715 -21.507,10.652 -22.013,9.562 -22.464,8.448 -22.859,7.312 -23.196,6.159 -23.476,4.990">
        <lane id="ring_m2_0" index="0" speed="25.000" length="14.966" width="4.000" shape="-11.430,23.350 -11.539,23.299 -12.691,22.692 -13.812,22.028 -14.897,21.309 -15.945,20.537 -16.953,19.712 -17.918,18.839 -18.839,17.918 -19.712,16.953 -20.537,15.945 -21.309,14.897 -22.028,13.812 -22.692,12.691 -23.299,11.539 -23.350,11.430"/>
        <lane id="ring_m2_1" index="1" speed="25.000" length="14.966" width="4.000" shape="-10.453,19.352 -10.739,19.202 -11.686,18.640 -12.605,18.031 -13.491,17.377 -14.345,16.680 -15.162,15.941 -15.941,15.162 -16.680,14.345 -17.377,13.491 -18.031,12.605 -18.640,11.686 -19.202,10.739 -19.352,10.453"/>
    </edge>
    <edge id="ring_m3" from="m3" to="d0" priority="2" spreadType="center" shape="-23.476,-4.990 -23.196,-6.159 -22.859,-7.312 -22.464,-8.448 -22.013,-9.562 -21.507,-10.652 -20.947,-11.715 -20.334,-12.749 -19.670,-13.751 -18.957,-14.718 -18.196,-15.649 -17.390,-16.540 -16.540,-17.390 -15.649,-18.196 -14.718,-18.957 -13.751,-19.670 -12.749,-20.334 -11.715,-20.947 -10.652,-21.507 -9.562,-22.013 -8.448,-22.464 -7.312,-22.859 -6.159,-23.196 -4.990,-23.476">
        <lane id="ring_m3_0" index="0" speed="25.000" length="14.966" width="4.000" shape="-23.350,-11.430 -23.299,-11.539 -22.692,-12.691 -22.028,-13.812 -21.309,-14.897 -20.537,-15.945 -19.712,-16.953 -18.839,-17.918 -17.918,-18.839 -16.953,-19.712 -15.945,-20.537 -14.897,-21.309 -13.812,-22.028 -12.691,-22.692 -11.539,-23.299 -11.430,-23.350"/>
        <lane id="ring_m3_1" index="1" speed="25.000" length="14.966" width="4.000" shape="-19.352,-10.453 -19.202,-10.739 -18.640,-11.686 -18.031,-12.605 -17.377,-13.491 -16.680,-14.345 -15.941,-15.162 -15.162,-15.941 -14.345,-16.680 -13.491,-17.377 -12.605,-18.031 -11.686,-18.640 -10.739,-19.202 -10.453,-19.352"/>
    </edge>

    <junction id="d0" type="priority" x="-4.990" y="-23.476" incLanes="ring_m3_0 ring_m3_1" intLanes=":d0_0_0 :d0_1_0 :d0_4_0 :d0_3_0" shape="3.627,-19.662 2.162,-27.913 -0.990,-31.132 -8.990,-31.132 -11.914,-25.330 -9.961,-17.338">
        <request index="0" response="0000" foes="0000" cont="0"/>
        <request index="1" response="0000" foes="0100" cont="0"/>
        <request index="2" response="0010" foes="0010" cont="1"/>
        <request index="3" response="0000" foes="0000" cont="0"/>
    </junction>
    <junction id="d1" type="priority" x="23.476" y="-4.990" incLanes="ring_m0_0 ring_m0_1" intLanes=":d1_0_0 :d1_1_0 :d1_4_0 :d1_3_0" shape="19.665,3.606 27.907,2.159 31.126,-0.990 31.126,-8.990 25.330,-11.910 17.347,-9.953">
        <request index="0" response="0000" foes="0000" cont="0"/>
        <request index="1" response="0000" foes="0100" cont="0"/>
        <request index="2" response="0010" foes="0010" cont="1"/>
        <request index="3" response="0000" foes="0000" cont="0"/>
    </junction>
    <junction id="d2" type="priority" x="4.990" y="23.476" incLanes="ring_m1_0 ring_m1_1" intLanes=":d2_0_0 :d2_1_0 :d2_4_0 :d2_3_0" shape="0.990,31.129 8.990,31.129 11.910,25.330 9.953,17.347 -3.624,19.663 -2.159,27.913">
        <request index="0" response="0000" foes="0000" cont="0"/>
        <request index="1" response="0000" foes="0100" cont="0"/>
        <request index="2" response="0010" foes="0010" cont="1"/>
        <request index="3" response="0000" foes="0000" cont="0"/>
    </junction>
    <junction id="d3" type="priority" x="-23.476" y="4.990" incLanes="ring_m2_0 ring_m2_1" intLanes=":d3_0_0 :d3_1_0 :d3_4_0 :d3_3_0" shape="-25.330,11.914 -17.338,9.961 -19.664,-3.609 -27.907,-2.162 -31.129,0.990 -31.129,8.990">
        <request index="0" response="0000" foes="0000" cont="0"/>
        <request index="1" response="0000" foes="0100" cont="0"/>
        <request index="2" response="0010" foes="0010" cont="1"/>
        <request index="3" response="0000" foes="0000" cont="0"/>
    </junction>
    <junction id="in_end0" type="dead_end" x="4.990" y="-123.476" incLanes="" intLanes="" shape="0.990,-123.476 8.990,-123.476"/>
    <junction id="in_end1" type="dead_end" x="123.476" y="4.990" incLanes="" intLanes="" shape="123.476,0.990 123.476,8.990"/>
    <junction id="in_end2" type="dead_end" x="-4.990" y="123.476" incLanes="" intLanes="" shape="-0.990,123.476 -8.990,123.476"/>
    <junction id="in_end3" type="dead_end" x="-123.476" y="-4.990" incLanes="" intLanes="" shape="-123.476,-0.990 -123.476,-8.990"/>
    <junction id="m0" type="priority" x="4.990" y="-23.476" incLanes="in0_0 in0_1 ring_d0_0 ring_d0_1" intLanes=":m0_0_0 :m0_0_1 :m0_2_0 :m0_2_1" shape="9.953,-17.347 11.910,-25.330 8.990,-31.129 0.990,-31.129 -2.159,-27.913 -3.624,-19.663">
        <request index="0" response="0100" foes="0100" cont="0"/>
        <request index="1" response="1100" foes="1100" cont="0"/>
        <request index="2" response="0000" foes="0011" cont="0"/>
        <request index="3" response="0000" foes="0010" cont="0"/>
    </junction>
    <junction id="m1" type="priority" x="23.476" y="4.990" incLanes="in1_0 in1_1 ring_d1_0 ring_d1_1" intLanes=":m1_0_0 :m1_0_1 :m1_2_0 :m1_2_1" shape="31.126,8.990 31.126,0.990 27.907,-2.159 19.665,-3.606 17.347,9.953 25.330,11.910">
        <request index="0" response="0100" foes="0100" cont="0"/>
        <request index="1" response="1100" foes="1100" cont="0"/>
        <request index="2" response="0000" foes="0011" cont="0"/>
        <request index="3" response="0000" foes="0010" cont="0"/>
    </junction>
    <junction id="m2" type="priority" x="-4.990" y="23.476" incLanes="in2_0 in2_1 ring_d2_0 ring_d2_1" intLanes=":m2_0_0 :m2_0_1 :m2_2_0 :m2_2_1" shape="-8.990,31.132 -0.990,31.132 2.162,27.913 3.627,19.662 -9.961,17.338 -11.914,25.330">
        <request index="0" response="0100" foes="0100" cont="0"/>
        <request index="1" response="1100" foes="1100" cont="0"/>
        <request index="2" response="0000" foes="0011" cont="0"/>
        <request index="3" response="0000" foes="0010" cont="0"/>
    </junction>
    <junction id="m3" type="priority" x="-23.476" y="-4.990" incLanes="in3_0 in3_1 ring_d3_0 ring_d3_1" intLanes=":m3_0_0 :m3_0_1 :m3_2_0 :m3_2_1" shape="-17.338,-9.961 -25.330,-11.914 -31.129,-8.990 -31.129,-0.990 -27.907,2.162 -19.664,3.609">
        <request index="0" response="0100" foes="0100" cont="0"/>
        <request index="1" response="1100" foes="1100" cont="0"/>
        <request index="2" response="0000" foes="0011" cont="0"/>
        <request index="3" response="0000" foes="0010" cont="0"/>
    </junction>
    <junction id="out_end0" type="dead_end" x="-4.990" y="-123.476" incLanes="out0_0 out0_1" intLanes="" shape="-8.990,-123.476 -0.990,-123.476"/>
    <junction id="out_end1" type="dead_end" x="123.476" y="-4.990" incLanes="out1_0 out1_1" intLanes="" shape="123.476,-8.990 123.476,-0.990"/>
    <junction id="out_end2" type="dead_end" x="4.990" y="123.476" incLanes="out2_0 out2_1" intLanes="" shape="8.990,123.476 0.990,123.476"/>
    <junction id="out_end3" type="dead_end" x="-123.476" y="4.990" incLanes="out3_0 out3_1" intLanes="" shape="-123.476,8.990 -123.476,0.990"/>

    <junction id=":d0_4_0" type="internal" x="-6.354" y="-22.528" incLanes=":d0_2_0 ring_m3_0" intLanes=":d0_1_0"/>
    <junction id=":d1_4_0" type="internal" x="22.504" y="-6.412" incLanes=":d1_2_0 ring_m0_0" intLanes=":d1_1_0"/>
    <junction id=":d2_4_0" type="internal" x="6.378" y="22.544" incLanes=":d2_2_0 ring_m1_0" intLanes=":d2_1_0"/>
    <junction id=":d3_4_0" type="internal" x="-22.488" y="6.389" incLanes=":d3_2_0 ring_m2_0" intLanes=":d3_1_0"/>

    <connection from="in0" to="ring_m0" fromLane="0" toLane="0" via=":m0_0_0" dir="r" state="m" visibility="9.000"/>
    <connection from="in0" to="ring_m0" fromLane="1" toLane="1" via=":m0_0_1" dir="r" state="m" visibility="9.000"/>
    <connection from="in1" to="ring_m1" fromLane="0" toLane="0" via=":m1_0_0" dir="r" state="m" visibility="9.000"/>
    <connection from="in1" to="ring_m1" fromLane="1" toLane="1" via=":m1_0_1" dir="r" state="m" visibility="9.000"/>
    <connection from="in2" to="ring_m2" fromLane="0" toLane="0" via=":m2_0_0" dir="r" state="m" visibility="9.000"/>
    <connection from="in2" to="ring_m2" fromLane="1" toLane="1" via=":m2_0_1" dir="r" state="m" visibility="9.000"/>
    <connection from="in3" to="ring_m3" fromLane="0" toLane="0" via=":m3_0_0" dir="r" state="m" visibility="9.000"/>
    <connection from="in3" to="ring_m3" fromLane="1" toLane="1" via=":m3_0_1" dir="r" state="m" visibility="9.000"/>
    <connection from="ring_d0" to="ring_m0" fromLane="0" toLane="0" via=":m0_2_0" dir="s" state="M"/>
    <connection from="ring_d0" to="ring_m0" fromLane="1" toLane="1" via=":m0_2_1" dir="s" state="M"/>
    <connection from="ring_d1" to="ring_m1" fromLane="0" toLane="0" via=":m1_2_0" dir="s" state="M"/>
    <connection from="ring_d1" to="ring_m1" fromLane="1" toLane="1" via=":m1_2_1" dir="s" state="M"/>
    <connection from="ring_d2" to="ring_m2" fromLane="0" toLane="0" via=":m2_2_0" dir="s" state="M"/>
    <connection from="ring_d2" to="ring_m2" fromLane="1" toLane="1" via=":m2_2_1" dir="s" state="M"/>
    <connection from="ring_d3" to="ring_m3" fromLane="0" toLane="0" via=":m3_2_0" dir="s" state="M"/>
    <connection from="ring_d3" to="ring_m3" fromLane="1" toLane="1" via=":m3_2_1" dir="s" state="M"/>
    <connection from="ring_m0" to="out1" fromLane="0" toLane="0" via=":d1_0_0" dir="r" state="M"/>
    <connection from="ring_m0" to="ring_d1" fromLane="0" toLane="0" via=":d1_1_0" dir="s" state="M"/>
    <connection from="ring_m0" to="out1" fromLane="1" toLane="1" via=":d1_2_0" dir="r" state="m"/>
    <connection from="ring_m0" to="ring_d1" fromLane="1" toLane="1" via=":d1_3_0" dir="s" state="M"/>
    <connection from="ring_m1" to="out2" fromLane="0" toLane="0" via=":d2_0_0" dir="r" state="M"/>
    <connection from="ring_m1" to="ring_d2" fromLane="0" toLane="0" via=":d2_1_0" dir="s" state="M"/>
    <connection from="ring_m1" to="out2" fromLane="1" toLane="1" via=":d2_2_0" dir="r" state="m"/>
    <connection from="ring_m1" to="ring_d2" fromLane="1" toLane="1" via=":d2_3_0" dir="s" state="M"/>
    <connection from="ring_m2" to="out3" fromLane="0" toLane="0" via=":d3_0_0" dir="r" state="M"/>
    <connection from="ring_m2" to="ring_d3" fromLane="0" toLane="0" via=":d3_1_0" dir="s" state="M"/>
    <connection from="ring_m2" to="out3" fromLane="1" toLane="1" via=":d3_2_0" dir="r" state="m"/>
    <connection from="ring_m2" to="ring_d3" fromLane="1" toLane="1" via=":d3_3_0" dir="s" state="M"/>
    <connection from="ring_m3" to="out0" fromLane="0" toLane="0" via=":d0_0_0" dir="r" state="M"/>
    <connection from="ring_m3" to="ring_d0" fromLane="0" toLane="0" via=":d0_1_0" dir="s" state="M"/>
    <connection from="ring_m3" to="out0" fromLane="1" toLane="1" via=":d0_2_0" dir="r" state="m"/>
    <connection from="ring_m3" to="ring_d0" fromLane="1" toLane="1" via=":d0_3_0" dir="s" state="M"/>

    <connection from=":d0_0" to="out0" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":d0_1" to="ring_d0" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":d0_2" to="out0" fromLane="0" toLane="1" via=":d0_4_0" dir="r" state="m"/>
    <connection from=":d0_4" to="out0" fromLane="0" toLane="1" dir="r" state="M"/>
    <connection from=":d0_3" to="ring_d0" fromLane="0" toLane="1" dir="s" state="M"/>
    <connection from=":d1_0" to="out1" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":d1_1" to="ring_d1" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":d1_2" to="out1" fromLane="0" toLane="1" via=":d1_4_0" dir="r" state="m"/>
    <connection from=":d1_4" to="out1" fromLane="0" toLane="1" dir="r" state="M"/>
    <connection from=":d1_3" to="ring_d1" fromLane="0" toLane="1" dir="s" state="M"/>
    <connection from=":d2_0" to="out2" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":d2_1" to="ring_d2" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":d2_2" to="out2" fromLane="0" toLane="1" via=":d2_4_0" dir="r" state="m"/>
    <connection from=":d2_4" to="out2" fromLane="0" toLane="1" dir="r" state="M"/>
    <connection from=":d2_3" to="ring_d2" fromLane="0" toLane="1" dir="s" state="M"/>
    <connection from=":d3_0" to="out3" fromLane="0" toLane="0" dir="r" state="M"/>
    <connection from=":d3_1" to="ring_d3" fromLane="0" toLane="0" dir="s" state="M"/>
    <connection from=":d3_2" to="out3" fromLane="0" toLane="1" via=":d3_4_0" dir="r" state="m"/>
    <connection from=":d3_4" to="out3" fromLane="0" toLane="1" dir="r" state="M"/>
    <connection from=":d3_3" to="ring_d3" fromLane="0" toLane="1" dir="s" state="M"/>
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

    <roundabout nodes="d0 d1 d2 d3 m0 m1 m2 m3" edges="ring_d0 ring_d1 ring_d2 ring_d3 ring_m0 ring_m1 ring_m2 ring_m3"/>

</net>
