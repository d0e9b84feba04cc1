<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription fmiVersion="2.0" modelName="TwoTrack" guid="{9c4e2a71-3f6b-4d58-b0e2-7a1c5d8f3e26}"
  description="Two-track (four-wheel) vehicle: quasi-static longitudinal and lateral load transfer (CG height, track widths, roll-stiffness distribution), Pacejka Magic Formula lateral tires with load dependence, rear-wheel drive or a front/rear traction split, steering actuator with lag and rate limit (on by default), per-axle tire-parameter scales; ISO 8855 axes, SI units; fixed-step RK4 (h_int) inside each communication step. Higher-fidelity plant for the GCMPC steer-by-wire driver assistance (Massera, Terra, Wolf)."
  generationTool="gcmpc-fmu fmu_build" author="gcmpc-fmu" version="0.1.0" license="BSD-3-Clause"
  variableNamingConvention="flat" numberOfEventIndicators="0">
  <CoSimulation modelIdentifier="TwoTrack" canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUstate="true" canSerializeFMUstate="true" canNotUseMemoryManagementFunctions="true"
    canInterpolateInputs="false" maxOutputDerivativeOrder="0" canRunAsynchronuously="false"
    canBeInstantiatedOnlyOncePerProcess="false" providesDirectionalDerivative="false">
    <SourceFiles>
      <File name="fmi2Functions.c"/>
      <File name="cosimulation.c"/>
      <File name="model.c"/>
    </SourceFiles>
  </CoSimulation>
  <UnitDefinitions>
    <Unit name="rad"><BaseUnit rad="1"/></Unit>
    <Unit name="m/s2"><BaseUnit m="1" s="-2"/></Unit>
    <Unit name="1"><BaseUnit/></Unit>
    <Unit name="m"><BaseUnit m="1"/></Unit>
    <Unit name="m/s"><BaseUnit m="1" s="-1"/></Unit>
    <Unit name="rad/s"><BaseUnit rad="1" s="-1"/></Unit>
    <Unit name="N"><BaseUnit kg="1" m="1" s="-2"/></Unit>
    <Unit name="kg"><BaseUnit kg="1"/></Unit>
    <Unit name="kg.m2"><BaseUnit kg="1" m="2"/></Unit>
    <Unit name="s"><BaseUnit s="1"/></Unit>
    <Unit name="1/rad"><BaseUnit rad="-1"/></Unit>
  </UnitDefinitions>
  <LogCategories>
    <Category name="logStatusError" description="errors, e.g. an invalid parameter (always logged)"/>
    <Category name="logStatusWarning" description="warnings"/>
  </LogCategories>
  <DefaultExperiment startTime="0" stopTime="10" stepSize="0.02"/>
  <ModelVariables>
    <!-- index 1 -->
    <ScalarVariable name="delta_cmd" valueReference="1" description="road-wheel angle command, positive left (through the actuator when it is on)" causality="input" variability="continuous">
      <Real unit="rad" start="0"/>
    </ScalarVariable>
    <!-- index 2 -->
    <ScalarVariable name="ax_cmd" valueReference="2" description="longitudinal traction demand per unit mass (split front/rear by drive_split_front)" causality="input" variability="continuous">
      <Real unit="m/s2" start="0"/>
    </ScalarVariable>
    <!-- index 3 -->
    <ScalarVariable name="Cf_scale" valueReference="3" description="front cornering-stiffness multiplier (scales B; &gt; 0)" causality="input" variability="continuous">
      <Real unit="1" start="1"/>
    </ScalarVariable>
    <!-- index 4 -->
    <ScalarVariable name="Cr_scale" valueReference="4" description="rear cornering-stiffness multiplier (scales B; &gt; 0)" causality="input" variability="continuous">
      <Real unit="1" start="1"/>
    </ScalarVariable>
    <!-- index 5 -->
    <ScalarVariable name="mu_f_scale" valueReference="5" description="front friction multiplier (scales D, B / mu_scale keeps the stiffness; &gt; 0)" causality="input" variability="continuous">
      <Real unit="1" start="1"/>
    </ScalarVariable>
    <!-- index 6 -->
    <ScalarVariable name="mu_r_scale" valueReference="6" description="rear friction multiplier (scales D, B / mu_scale keeps the stiffness; &gt; 0)" causality="input" variability="continuous">
      <Real unit="1" start="1"/>
    </ScalarVariable>
    <!-- index 7 -->
    <ScalarVariable name="Rmu_f_scale" valueReference="7" description="front sliding/peak ratio multiplier (through C; &gt; 0)" causality="input" variability="continuous">
      <Real unit="1" start="1"/>
    </ScalarVariable>
    <!-- index 8 -->
    <ScalarVariable name="Rmu_r_scale" valueReference="8" description="rear sliding/peak ratio multiplier (through C; &gt; 0)" causality="input" variability="continuous">
      <Real unit="1" start="1"/>
    </ScalarVariable>
    <!-- index 9 -->
    <ScalarVariable name="X" valueReference="10" description="global position x of the CG" causality="output" variability="continuous" initial="calculated">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- index 10 -->
    <ScalarVariable name="Y" valueReference="11" description="global position y of the CG" causality="output" variability="continuous" initial="calculated">
      <Real unit="m"/>
    </ScalarVariable>
    <!-- index 11 -->
    <ScalarVariable name="psi" valueReference="12" description="heading (yaw angle) from global X, positive left" causality="output" variability="continuous" initial="calculated">
      <Real unit="rad"/>
    </ScalarVariable>
    <!-- index 12 -->
    <ScalarVariable name="vx" valueReference="13" description="longitudinal velocity (body x)" causality="output" variability="continuous" initial="calculated">
      <Real unit="m/s"/>
    </ScalarVariable>
    <!-- index 13 -->
    <ScalarVariable name="vy" valueReference="14" description="lateral velocity at the CG (body y, positive left)" causality="output" variability="continuous" initial="calculated">
      <Real unit="m/s"/>
    </ScalarVariable>
    <!-- index 14 -->
    <ScalarVariable name="r" valueReference="15" description="yaw rate, positive left" causality="output" variability="continuous" initial="calculated">
      <Real unit="rad/s"/>
    </ScalarVariable>
    <!-- index 15 -->
    <ScalarVariable name="ay" valueReference="16" description="lateral acceleration (body y) = sum of body-y wheel forces / m" causality="output" variability="continuous" initial="calculated">
      <Real unit="m/s2"/>
    </ScalarVariable>
    <!-- index 16 -->
    <ScalarVariable name="beta" valueReference="17" description="sideslip angle at the CG atan2(vy, max(vx, vx_min))" causality="output" variability="continuous" initial="calculated">
      <Real unit="rad"/>
    </ScalarVariable>
    <!-- index 17 -->
    <ScalarVariable name="alpha_f" valueReference="18" description="front axle slip angle = mean of the front wheels'" causality="output" variability="continuous" initial="calculated">
      <Real unit="rad"/>
    </ScalarVariable>
    <!-- index 18 -->
    <ScalarVariable name="alpha_r" valueReference="19" description="rear axle slip angle = mean of the rear wheels'" causality="output" variability="continuous" initial="calculated">
      <Real unit="rad"/>
    </ScalarVariable>
    <!-- index 19 -->
    <ScalarVariable name="Fyf" valueReference="20" description="front axle lateral force = sum of the front wheels' (tire axes)" causality="output" variability="continuous" initial="calculated">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 20 -->
    <ScalarVariable name="Fyr" valueReference="21" description="rear axle lateral force = sum of the rear wheels'" causality="output" variability="continuous" initial="calculated">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 21 -->
    <ScalarVariable name="delta" valueReference="22" description="actual road-wheel angle" causality="output" variability="continuous" initial="calculated">
      <Real unit="rad"/>
    </ScalarVariable>
    <!-- index 22 -->
    <ScalarVariable name="Fzf" valueReference="23" description="front axle normal load (with longitudinal transfer)" causality="output" variability="continuous" initial="calculated">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 23 -->
    <ScalarVariable name="Fzr" valueReference="24" description="rear axle normal load (with longitudinal transfer)" causality="output" variability="continuous" initial="calculated">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 24 -->
    <ScalarVariable name="ax" valueReference="25" description="longitudinal acceleration (body x) = sum of body-x wheel forces / m" causality="output" variability="continuous" initial="calculated">
      <Real unit="m/s2"/>
    </ScalarVariable>
    <!-- index 25 -->
    <ScalarVariable name="alpha_fl" valueReference="60" description="slip angle of wheel fl" causality="output" variability="continuous" initial="calculated">
      <Real unit="rad"/>
    </ScalarVariable>
    <!-- index 26 -->
    <ScalarVariable name="alpha_fr" valueReference="61" description="slip angle of wheel fr" causality="output" variability="continuous" initial="calculated">
      <Real unit="rad"/>
    </ScalarVariable>
    <!-- index 27 -->
    <ScalarVariable name="alpha_rl" valueReference="62" description="slip angle of wheel rl" causality="output" variability="continuous" initial="calculated">
      <Real unit="rad"/>
    </ScalarVariable>
    <!-- index 28 -->
    <ScalarVariable name="alpha_rr" valueReference="63" description="slip angle of wheel rr" causality="output" variability="continuous" initial="calculated">
      <Real unit="rad"/>
    </ScalarVariable>
    <!-- index 29 -->
    <ScalarVariable name="Fy_fl" valueReference="64" description="lateral force of wheel fl (tire axes)" causality="output" variability="continuous" initial="calculated">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 30 -->
    <ScalarVariable name="Fy_fr" valueReference="65" description="lateral force of wheel fr (tire axes)" causality="output" variability="continuous" initial="calculated">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 31 -->
    <ScalarVariable name="Fy_rl" valueReference="66" description="lateral force of wheel rl (tire axes)" causality="output" variability="continuous" initial="calculated">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 32 -->
    <ScalarVariable name="Fy_rr" valueReference="67" description="lateral force of wheel rr (tire axes)" causality="output" variability="continuous" initial="calculated">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 33 -->
    <ScalarVariable name="Fz_fl" valueReference="68" description="normal load of wheel fl (static + quasi-static transfer, &gt;= 0)" causality="output" variability="continuous" initial="calculated">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 34 -->
    <ScalarVariable name="Fz_fr" valueReference="69" description="normal load of wheel fr (static + quasi-static transfer, &gt;= 0)" causality="output" variability="continuous" initial="calculated">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 35 -->
    <ScalarVariable name="Fz_rl" valueReference="70" description="normal load of wheel rl (static + quasi-static transfer, &gt;= 0)" causality="output" variability="continuous" initial="calculated">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 36 -->
    <ScalarVariable name="Fz_rr" valueReference="71" description="normal load of wheel rr (static + quasi-static transfer, &gt;= 0)" causality="output" variability="continuous" initial="calculated">
      <Real unit="N"/>
    </ScalarVariable>
    <!-- index 37 -->
    <ScalarVariable name="m" valueReference="30" description="vehicle mass (&gt; 0)" causality="parameter" variability="tunable" initial="exact">
      <Real unit="kg" start="1231"/>
    </ScalarVariable>
    <!-- index 38 -->
    <ScalarVariable name="Iz" valueReference="31" description="yaw moment of inertia (&gt; 0)" causality="parameter" variability="tunable" initial="exact">
      <Real unit="kg.m2" start="2034.5"/>
    </ScalarVariable>
    <!-- index 39 -->
    <ScalarVariable name="a" valueReference="32" description="CG to front axle (&gt; 0)" causality="parameter" variability="tunable" initial="exact">
      <Real unit="m" start="1.07"/>
    </ScalarVariable>
    <!-- index 40 -->
    <ScalarVariable name="b" valueReference="33" description="CG to rear axle (&gt; 0)" causality="parameter" variability="tunable" initial="exact">
      <Real unit="m" start="1.4"/>
    </ScalarVariable>
    <!-- index 41 -->
    <ScalarVariable name="mu" valueReference="36" description="tire-road friction coefficient (&gt; 0)" causality="parameter" variability="tunable" initial="exact">
      <Real unit="1" start="1"/>
    </ScalarVariable>
    <!-- index 42 -->
    <ScalarVariable name="g" valueReference="39" description="gravitational acceleration (&gt; 0)" causality="parameter" variability="tunable" initial="exact">
      <Real unit="m/s2" start="9.81"/>
    </ScalarVariable>
    <!-- index 43 -->
    <ScalarVariable name="h_int" valueReference="40" description="internal fixed RK4 step of the co-simulation build, in [1e-7, 0.1] s" causality="parameter" variability="tunable" initial="exact">
      <Real unit="s" start="0.001"/>
    </ScalarVariable>
    <!-- index 44 -->
    <ScalarVariable name="vx_min" valueReference="41" description="low-speed regularization: wheel slip angles use max(vx_w, vx_min) (&gt; 0)" causality="parameter" variability="tunable" initial="exact">
      <Real unit="m/s" start="1"/>
    </ScalarVariable>
    <!-- index 45 -->
    <ScalarVariable name="actuator_enabled" valueReference="42" description="steering actuator on (default): delta follows delta_cmd through a first-order lag with a rate limit" causality="parameter" variability="fixed" initial="exact">
      <Boolean start="true"/>
    </ScalarVariable>
    <!-- index 46 -->
    <ScalarVariable name="actuator_tau" valueReference="43" description="actuator time constant (&gt; 0)" causality="parameter" variability="tunable" initial="exact">
      <Real unit="s" start="0.05"/>
    </ScalarVariable>
    <!-- index 47 -->
    <ScalarVariable name="actuator_rate_max" valueReference="44" description="actuator road-wheel rate limit (&gt; 0)" causality="parameter" variability="tunable" initial="exact">
      <Real unit="rad/s" start="1"/>
    </ScalarVariable>
    <!-- index 48 -->
    <ScalarVariable name="X0" valueReference="50" description="initial X" causality="parameter" variability="fixed" initial="exact">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 49 -->
    <ScalarVariable name="Y0" valueReference="51" description="initial Y" causality="parameter" variability="fixed" initial="exact">
      <Real unit="m" start="0"/>
    </ScalarVariable>
    <!-- index 50 -->
    <ScalarVariable name="psi0" valueReference="52" description="initial heading" causality="parameter" variability="fixed" initial="exact">
      <Real unit="rad" start="0"/>
    </ScalarVariable>
    <!-- index 51 -->
    <ScalarVariable name="vx0" valueReference="53" description="initial longitudinal velocity (&gt;= 0)" causality="parameter" variability="fixed" initial="exact">
      <Real unit="m/s" start="10"/>
    </ScalarVariable>
    <!-- index 52 -->
    <ScalarVariable name="vy0" valueReference="54" description="initial lateral velocity" causality="parameter" variability="fixed" initial="exact">
      <Real unit="m/s" start="0"/>
    </ScalarVariable>
    <!-- index 53 -->
    <ScalarVariable name="r0" valueReference="55" description="initial yaw rate" causality="parameter" variability="fixed" initial="exact">
      <Real unit="rad/s" start="0"/>
    </ScalarVariable>
    <!-- index 54 -->
    <ScalarVariable name="pB_f" valueReference="80" description="Magic Formula stiffness factor B, front, at nominal load and mu = 1 (&gt; 0)" causality="parameter" variability="tunable" initial="exact">
      <Real unit="1/rad" start="15.87256"/>
    </ScalarVariable>
    <!-- index 55 -->
    <ScalarVariable name="pC_f" valueReference="81" description="Magic Formula shape factor C, front, in (1, 2)" causality="parameter" variability="tunable" initial="exact">
      <Real unit="1" start="1.127537"/>
    </ScalarVariable>
    <!-- index 56 -->
    <ScalarVariable name="pD_f" valueReference="82" description="Magic Formula peak factor, front: D = pD mu Fz (1 + pDz dfz) (&gt; 0)" causality="parameter" variability="tunable" initial="exact">
      <Real unit="1" start="0.8163265"/>
    </ScalarVariable>
    <!-- index 57 -->
    <ScalarVariable name="pE_f" valueReference="83" description="Magic Formula curvature factor E, front, in (-10, 1)" causality="parameter" variability="tunable" initial="exact">
      <Real unit="1" start="-2.834676"/>
    </ScalarVariable>
    <!-- index 58 -->
    <ScalarVariable name="pB_r" valueReference="84" description="Magic Formula stiffness factor B, rear, at nominal load and mu = 1 (&gt; 0)" causality="parameter" variability="tunable" initial="exact">
      <Real unit="1/rad" start="26.99819"/>
    </ScalarVariable>
    <!-- index 59 -->
    <ScalarVariable name="pC_r" valueReference="85" description="Magic Formula shape factor C, rear, in (1, 2)" causality="parameter" variability="tunable" initial="exact">
      <Real unit="1" start="1.127537"/>
    </ScalarVariable>
    <!-- index 60 -->
    <ScalarVariable name="pD_r" valueReference="86" description="Magic Formula peak factor, rear (&gt; 0)" causality="parameter" variability="tunable" initial="exact">
      <Real unit="1" start="0.8163265"/>
    </ScalarVariable>
    <!-- index 61 -->
    <ScalarVariable name="pE_r" valueReference="87" description="Magic Formula curvature factor E, rear, in (-10, 1)" causality="parameter" variability="tunable" initial="exact">
      <Real unit="1" start="-2.80325"/>
    </ScalarVariable>
    <!-- index 62 -->
    <ScalarVariable name="pDz_f" valueReference="88" description="load dependence of D, front: (1 + pDz dfz), dfz = (Fz - Fz0)/Fz0, in [-0.5, 0.5]" causality="parameter" variability="tunable" initial="exact">
      <Real unit="1" start="-0.1"/>
    </ScalarVariable>
    <!-- index 63 -->
    <ScalarVariable name="pDz_r" valueReference="89" description="load dependence of D, rear, in [-0.5, 0.5]" causality="parameter" variability="tunable" initial="exact">
      <Real unit="1" start="-0.1"/>
    </ScalarVariable>
    <!-- index 64 -->
    <ScalarVariable name="pBz_f" valueReference="90" description="load dependence of B, front: (1 + pBz dfz), in [-0.5, 0.5]" causality="parameter" variability="tunable" initial="exact">
      <Real unit="1" start="-0.2"/>
    </ScalarVariable>
    <!-- index 65 -->
    <ScalarVariable name="pBz_r" valueReference="91" description="load dependence of B, rear, in [-0.5, 0.5]" causality="parameter" variability="tunable" initial="exact">
      <Real unit="1" start="-0.2"/>
    </ScalarVariable>
    <!-- index 66 -->
    <ScalarVariable name="h_cg" valueReference="92" description="CG height above ground (0 = no load transfer), in [0, 2] m" causality="parameter" variability="tunable" initial="exact">
      <Real unit="m" start="0.5"/>
    </ScalarVariable>
    <!-- index 67 -->
    <ScalarVariable name="track_f" valueReference="93" description="front track width (&gt; 0)" causality="parameter" variability="tunable" initial="exact">
      <Real unit="m" start="1.5"/>
    </ScalarVariable>
    <!-- index 68 -->
    <ScalarVariable name="track_r" valueReference="94" description="rear track width (&gt; 0)" causality="parameter" variability="tunable" initial="exact">
      <Real unit="m" start="1.5"/>
    </ScalarVariable>
    <!-- index 69 -->
    <ScalarVariable name="roll_stiffness_front" valueReference="95" description="front share of the roll stiffness (of the lateral load transfer), in [0, 1]" causality="parameter" variability="tunable" initial="exact">
      <Real unit="1" start="0.55"/>
    </ScalarVariable>
    <!-- index 70 -->
    <ScalarVariable name="drive_split_front" valueReference="96" description="front share of the traction force (0 = rear-wheel drive), in [0, 1]" causality="parameter" variability="tunable" initial="exact">
      <Real unit="1" start="0"/>
    </ScalarVariable>
  </ModelVariables>
  <ModelStructure>
    <Outputs>
      <Unknown index="9"/>
      <Unknown index="10"/>
      <Unknown index="11"/>
      <Unknown index="12"/>
      <Unknown index="13"/>
      <Unknown index="14"/>
      <Unknown index="15"/>
      <Unknown index="16"/>
      <Unknown index="17"/>
      <Unknown index="18"/>
      <Unknown index="19"/>
      <Unknown index="20"/>
      <Unknown index="21"/>
      <Unknown index="22"/>
      <Unknown index="23"/>
      <Unknown index="24"/>
      <Unknown index="25"/>
      <Unknown index="26"/>
      <Unknown index="27"/>
      <Unknown index="28"/>
      <Unknown index="29"/>
      <Unknown index="30"/>
      <Unknown index="31"/>
      <Unknown index="32"/>
      <Unknown index="33"/>
      <Unknown index="34"/>
      <Unknown index="35"/>
      <Unknown index="36"/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="9"/>
      <Unknown index="10"/>
      <Unknown index="11"/>
      <Unknown index="12"/>
      <Unknown index="13"/>
      <Unknown index="14"/>
      <Unknown index="15"/>
      <Unknown index="16"/>
      <Unknown index="17"/>
      <Unknown index="18"/>
      <Unknown index="19"/>
      <Unknown index="20"/>
      <Unknown index="21"/>
      <Unknown index="22"/>
      <Unknown index="23"/>
      <Unknown index="24"/>
      <Unknown index="25"/>
      <Unknown index="26"/>
      <Unknown index="27"/>
      <Unknown index="28"/>
      <Unknown index="29"/>
      <Unknown index="30"/>
      <Unknown index="31"/>
      <Unknown index="32"/>
      <Unknown index="33"/>
      <Unknown index="34"/>
      <Unknown index="35"/>
      <Unknown index="36"/>
    </InitialUnknowns>
  </ModelStructure>
</fmiModelDescription>
